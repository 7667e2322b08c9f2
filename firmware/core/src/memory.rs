//! What the firmware uses of flash and RAM, from cortex-m-rt's linker
//! symbols, and the stack's high-water mark from the painted stack
//! (cortex-m-rt's `paint-stack` feature fills the stack with `0xCCCCCCCC`
//! at reset; without it the high-water mark reads as the whole stack).

unsafe extern "C" {
    static __vector_table: u32;
    static __sidata: u32;
    static __sdata: u32;
    static __edata: u32;
    static __ebss: u32;
    static _stack_start: u32;
    static _stack_end: u32;
}

fn addr(sym: &u32) -> usize {
    sym as *const u32 as usize
}

/// Deepest stack use since reset, bytes: the painted words no longer
/// `0xCCCCCCCC`, counted from the bottom of the stack.
pub fn stack_high_water() -> usize {
    // SAFETY: only the symbols' addresses are taken.
    let (bottom, top) = unsafe { (addr(&_stack_end), addr(&_stack_start)) };
    let mut p = bottom;
    while p < top {
        // SAFETY: [bottom, top) is RAM, the stack region painted at reset.
        let word = unsafe { core::ptr::read_volatile(p as *const u32) };
        if word != 0xCCCC_CCCC {
            break;
        }
        p += 4;
    }
    top - p
}

/// Memory in use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Usage {
    /// Flash: the vector table, code and constants, and the initial values
    /// of `.data`, bytes.
    pub flash: usize,
    /// Static RAM: `.data` and `.bss`, bytes.
    pub static_ram: usize,
    /// [`stack_high_water`], bytes.
    pub stack_high_water: usize,
}

impl Usage {
    /// The figures now.
    pub fn now() -> Self {
        // SAFETY: only the symbols' addresses are taken.
        let (origin, sidata, sdata, edata, ebss) = unsafe {
            (
                addr(&__vector_table),
                addr(&__sidata),
                addr(&__sdata),
                addr(&__edata),
                addr(&__ebss),
            )
        };
        Self {
            flash: sidata + (edata - sdata) - origin,
            static_ram: ebss - sdata,
            stack_high_water: stack_high_water(),
        }
    }
}
