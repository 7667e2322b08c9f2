/* NUCLEO-F446RE (STM32F446RE): 512 KiB of flash at 0x08000000 in sectors
 * 0-3 of 16 KiB, 4 of 64 KiB, 5-7 of 128 KiB; 128 KiB of SRAM.
 *
 * Code and constants get sectors 0-5, the first 256 KiB (0x08000000 to
 * 0x0803FFFF). The policy tables get sectors 6 and 7: slot A at 0x08040000,
 * slot B at 0x08060000, 128 KiB each (a table of up to 131,056 bytes, the
 * slot less its 16 bytes of markers); src/flash.rs tells the store. The
 * linker never places anything there, and a `cargo run` (probe-rs) erases
 * only the sectors the ELF occupies, so a flashed table survives a new
 * firmware.
 *
 * RAM: the stack gets the lower 64 KiB and grows down from 0x20010000
 * towards 0x20000000; .data, .bss and .uninit get the upper 64 KiB (the
 * linker's RAM region). A stack that overflows then runs off the bottom
 * of SRAM into the reserved space below 0x20000000, where a store is a bus
 * fault (escalated to HardFault: the gate low, then the IWDG resets),
 * instead of growing down over .bss and corrupting the device's state in
 * silence, as with cortex-m-rt's default layout (stack at the top of RAM,
 * right above the statics). This is flip-link's layout without the tool,
 * at a fixed split: the firmware's statics are some 8.5 kB and the serve
 * loop's stack on the QEMU boards under 8 kB, so both halves have a wide
 * margin. The HardFault handler (src/main.rs, in assembly) finds MSP at
 * or near `_stack_end` then and sets it back to `_stack_start` before it
 * calls anything, so it has a stack to drive the gate low with.
 * `.cargo/config.toml` says how to use flip-link instead (it gives the
 * stack all the RAM the statics leave), which needs this split undone. */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 256K
  RAM   : ORIGIN = 0x20010000, LENGTH = 64K
}

/* The stack's top and bottom (cortex-m-rt's names: it PROVIDEs them from
 * RAM otherwise). `_stack_end` is also where `paint-stack` starts and what
 * sma_firmware_core::memory::stack_high_water scans from. */
_stack_start = 0x20010000;
_stack_end = 0x20000000;

/* The code must end where slot A begins (src/flash.rs, SLOT_A_ADDR). */
ASSERT(ORIGIN(FLASH) + LENGTH(FLASH) <= 0x08040000, "memory.x: FLASH overlaps the policy-table slots (sectors 6 and 7)");
/* The stack stays below the statics, at the bottom of SRAM. */
ASSERT(_stack_start == ORIGIN(RAM), "memory.x: the stack must end where the statics begin");
ASSERT(_stack_end == 0x20000000, "memory.x: the stack must reach down to the start of SRAM");
