//! Records how the `hil` binary was optimised (`hil --version` prints it:
//! the real-time suite refuses an unoptimised build, whose control step is
//! too slow for its deadlines under emulation) and the git commit built
//! (the ULog's `ver_sw`).

fn main() {
    let opt = std::env::var("OPT_LEVEL").unwrap_or_else(|_| "?".into());
    println!("cargo:rustc-env=HIL_OPT_LEVEL={opt}");
    println!("cargo:rerun-if-changed=build.rs");
    // The commit built, for the ULog's ver_sw (40 hex digits, as PX4
    // writes its own); zeros outside a git checkout.
    let commit = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .filter(|c| c.len() == 40 && c.bytes().all(|b| b.is_ascii_hexdigit()))
        .unwrap_or_else(|| "0".repeat(40));
    println!("cargo:rustc-env=HIL_GIT_COMMIT={commit}");
    if let Ok(head) = std::fs::read_to_string("../.git/HEAD") {
        println!("cargo:rerun-if-changed=../.git/HEAD");
        if let Some(r) = head.trim().strip_prefix("ref: ") {
            println!("cargo:rerun-if-changed=../.git/{r}");
        }
    }
}
