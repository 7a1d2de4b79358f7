//! Embeds the git commit the binary is built from as `CAIRN_GIT_COMMIT`
//! (`git rev-parse --short HEAD`, with `-dirty` when `git status
//! --porcelain` lists anything), for the header of docs/EXPERIMENTS.md.
//! Without git (or outside a checkout) it is `unknown`.
//!
//! Cargo reruns this script when HEAD moves (a commit, a checkout), when
//! the ref HEAD points to or `packed-refs` changes, when the index changes
//! (`git add`, `git commit`) and when a file of the workspace's crates
//! changes, so the `-dirty` mark follows edits as well as commits.

use std::path::{Path, PathBuf};
use std::process::Command;

fn git(dir: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).current_dir(dir).output().ok()?;
    if !out.status.success() {
        return None;
    }
    Some(String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// `rerun-if-changed` for `p` only when it exists: Cargo reruns a script
/// on every build when a path it names is missing.
fn watch(p: &Path) {
    if p.exists() {
        println!("cargo:rerun-if-changed={}", p.display());
    }
}

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or_else(|| ".".into()));
    let commit = match git(&manifest, &["rev-parse", "--short", "HEAD"]) {
        Some(hash) if !hash.is_empty() => {
            // `--git-path` resolves a linked worktree's HEAD and index (its
            // own git dir) and its refs (the common git dir) alike.
            // (relative to the directory git ran in, when relative).
            let path = |p: &str| git(&manifest, &["rev-parse", "--git-path", p]).map(|g| manifest.join(g));
            for p in ["HEAD", "index", "packed-refs"] {
                if let Some(p) = path(p) {
                    watch(&p);
                }
            }
            if let Some(p) = git(&manifest, &["symbolic-ref", "-q", "HEAD"]).and_then(|r| path(&r)) {
                watch(&p);
            }
            if let Some(root) = git(&manifest, &["rev-parse", "--show-toplevel"]).map(PathBuf::from) {
                for d in ["Cargo.toml", "Cargo.lock", "core", "proto", "client", "server", "migrations", "sim/src", "sim/Cargo.toml"] {
                    watch(&root.join(d));
                }
            }
            let dirty = git(&manifest, &["status", "--porcelain"]).is_some_and(|s| !s.is_empty());
            if dirty { format!("{hash}-dirty") } else { hash }
        }
        _ => "unknown".to_string(),
    };
    println!("cargo:rustc-env=CAIRN_GIT_COMMIT={commit}");
}
