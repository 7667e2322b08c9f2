/* QEMU mps2-an386 (Cortex-M4): 4 MiB at 0x00000000 (SSRAM1, the "flash"),
 * 4 MiB of RAM at 0x20000000. Code takes the first MiB; the policy-table
 * slots A and B take the next 3 MiB (sma_daq::store::layout), outside
 * what the linker may use. On a real board, set these to its flash and RAM
 * and the slot addresses to two erase-aligned regions of its flash. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 1M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}

/* The code must end where slot A begins (sma_daq::store::layout). */
ASSERT(ORIGIN(FLASH) + LENGTH(FLASH) <= 0x00100000, "memory.x: FLASH overlaps the policy-table slots");
