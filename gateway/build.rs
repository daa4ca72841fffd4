//! Records how the `hil` binary was optimised (`hil --version` prints it):
//! the real-time suite refuses an unoptimised build, whose control step is
//! too slow for its deadlines under emulation.

fn main() {
    let opt = std::env::var("OPT_LEVEL").unwrap_or_else(|_| "?".into());
    println!("cargo:rustc-env=HIL_OPT_LEVEL={opt}");
    println!("cargo:rerun-if-changed=build.rs");
}
