//! Stamps the binary with the commit it was built from (`AGENT_COMMIT`,
//! shown by `agent --version`), so that a run made with a copied binary
//! says which code made it: the short hash, `+changes` when the crates'
//! sources differ from it, `unknown` outside a git checkout. `AGENT_COMMIT`
//! in the build's environment (an image build, which has no `.git`) wins.

use std::path::Path;
use std::process::Command;

/// What the binary is built from: its sources and the workspace's lock.
const SOURCES: [&str; 5] = [
    "agent/src",
    "agent/Cargo.toml",
    "protocol",
    "Cargo.toml",
    "Cargo.lock",
];

fn git(root: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .current_dir(root)
        .args(args)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    println!("cargo:rerun-if-env-changed=AGENT_COMMIT");
    if let Some(commit) = std::env::var("AGENT_COMMIT").ok().filter(|c| !c.is_empty()) {
        println!("cargo:rustc-env=AGENT_COMMIT={commit}");
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for s in SOURCES {
        println!("cargo:rerun-if-changed=../{s}");
    }
    // A commit moves HEAD or the branch it names; in a linked worktree the
    // branches are in the common dir, not in the worktree's own git dir.
    for flag in ["--absolute-git-dir", "--git-common-dir"] {
        if let Some(dir) = git(&root, &["rev-parse", flag]) {
            for head in ["HEAD", "refs/heads", "packed-refs"] {
                let path = root.join(&dir).join(head);
                if path.exists() {
                    println!("cargo:rerun-if-changed={}", path.display());
                }
            }
        }
    }
    let commit = match git(&root, &["rev-parse", "--short", "HEAD"]) {
        Some(c) => {
            let mut args = vec!["status", "--porcelain", "--"];
            args.extend(SOURCES);
            match git(&root, &args) {
                Some(s) if s.is_empty() => c,
                _ => format!("{c}+changes"),
            }
        }
        None => "unknown".into(),
    };
    println!("cargo:rustc-env=AGENT_COMMIT={commit}");
}
