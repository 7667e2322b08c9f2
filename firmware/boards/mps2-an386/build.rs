//! Links the binaries with cortex-m-rt's `link.x` and this board's
//! `memory.x` (`../link.rs`, shared by every board).

include!("../link.rs");

fn main() {
    link_bins(&["-Tlink.x"]);
}
