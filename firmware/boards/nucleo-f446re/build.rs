//! Links the binary with cortex-m-rt's `link.x`, this board's `memory.x`
//! (`../link.rs`, shared by every board) and defmt's `defmt.x`.

include!("../link.rs");

fn main() {
    link_bins(&["--nmagic", "-Tlink.x", "-Tdefmt.x"]);
}
