// The build script of every board, which includes this file from its
// `build.rs`: puts the board's `memory.x` where cortex-m-rt's `link.x`
// finds it and links the binaries with `args` (here rather than in
// `.cargo/config.toml`, so that a build from the workspace root links the
// same way).

/// Puts `memory.x` in `OUT_DIR`, on the linker's search path, and passes
/// `args` to the linker of every binary.
fn link_bins(args: &[&str]) {
    let out = std::path::PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::copy("memory.x", out.join("memory.x")).expect("memory.x is readable");
    println!("cargo:rustc-link-search={}", out.display());
    for arg in args {
        println!("cargo:rustc-link-arg-bins={arg}");
    }
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=../link.rs");
}
