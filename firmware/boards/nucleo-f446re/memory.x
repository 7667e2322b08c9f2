/* NUCLEO-F446RE (STM32F446RE): 512 KiB of flash at 0x08000000 in sectors
 * 0-3 of 16 KiB, 4 of 64 KiB, 5-7 of 128 KiB; 128 KiB of SRAM.
 *
 * Code and constants get sectors 0-5, the first 256 KiB (0x08000000 to
 * 0x0803FFFF). The policy tables get sectors 6 and 7: slot A at 0x08040000,
 * slot B at 0x08060000, 128 KiB each (a table of up to 131,056 bytes, the
 * slot less its 16 bytes of markers); src/flash.rs tells the store. The
 * linker never places anything there, and a `cargo run` (probe-rs) erases
 * only the sectors the ELF occupies, so a flashed table survives a new
 * firmware. */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 256K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}

/* The code must end where slot A begins (src/flash.rs, SLOT_A_ADDR). */
ASSERT(ORIGIN(FLASH) + LENGTH(FLASH) <= 0x08040000, "memory.x: FLASH overlaps the policy-table slots (sectors 6 and 7)");
