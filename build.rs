//! Stamps the binary with the commit it is built from (`WAYMARK_BUILD_COMMIT`, `-dirty` when
//! tracked sources differ from it), so a bench cell names the code that produced it rather
//! than whatever the checkout holds when the cell finishes.

use std::path::Path;
use std::process::Command;

/// Where git keeps HEAD and the index: the stamp changes when they do.
const GIT_STATE: [&str; 4] = [".git/HEAD", ".git/index", ".git/refs/heads", ".git/packed-refs"];

/// The sources whose edits make the stamp `-dirty`.
const SOURCES: [&str; 8] = ["Cargo.toml", "Cargo.lock", "src", "envs", "datasets", "agents", "baselines", "registry"];

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    // Only paths that exist: cargo reruns the script on every build for a missing one.
    for path in GIT_STATE.iter().chain(&SOURCES).filter(|p| Path::new(p).exists()) {
        println!("cargo:rerun-if-changed={path}");
    }
    let stamp = match git(&["rev-parse", "--short", "HEAD"]) {
        Some(commit) => {
            let status = git(&[&["status", "--porcelain", "--untracked-files=no", "--"][..], &SOURCES].concat());
            if status.is_some_and(|s| !s.is_empty()) { format!("{commit}-dirty") } else { commit }
        }
        // Not a git checkout (a source archive): the cells say the commit is unknown.
        None => String::new(),
    };
    println!("cargo:rustc-env=WAYMARK_BUILD_COMMIT={stamp}");
}
