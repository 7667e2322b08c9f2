/* QEMU 7.2 netduinoplus2 (an STM32F405RG as QEMU models it): 1 MiB of flash
 * at 0x08000000 (read-only to the guest; QEMU models no flash interface),
 * and 192 KiB of SRAM at 0x20000000. QEMU's SRAM is not the chip's: an
 * STM32F405 has 128 KiB there (112 + 16) and 64 KiB of core-coupled RAM
 * (CCM) at 0x10000000, which QEMU 7.2 does not model (`info mtree`).
 *
 * The policy tables take the first 128 KiB: slots A and B of 64 KiB each
 * at 0x20000000 and 0x20010000 (a table of up to 65,520 bytes, the slot
 * less its 16 bytes of markers; src/lib.rs tells the store). The linker
 * gets the last 64 KiB for .data, .bss and the stack. On a real F405 that
 * RAM would be the CCM: ORIGIN = 0x10000000. */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM   : ORIGIN = 0x20020000, LENGTH = 64K
}

/* The firmware's RAM must not reach the table slots (src/lib.rs). */
ASSERT(ORIGIN(RAM) >= 0x20020000, "memory.x: RAM overlaps the policy-table slots (0x20000000, 128 KiB)");
