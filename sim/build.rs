//! Embeds the git commit the binary is built from as `CAIRN_GIT_COMMIT`
//! (`git rev-parse --short HEAD`, with `-dirty` when `git status
//! --porcelain` lists anything), for the header of docs/EXPERIMENTS.md,
//! and the code's id as `CAIRN_CODE_ID` ([`code_id`]), for `experiments
//! --reuse`. Without git (or outside a checkout) both are `unknown`.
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

/// The code's own id: a hash of the git trees of the crates, the proto,
/// the migrations and the manifests at HEAD (documentation and other files
/// left out), with `-dirty` when any of them has uncommitted changes. Two
/// commits that differ only in docs have the same id, so `experiments
/// --reuse` can carry on a run across a docs-only commit.
fn code_id(root: &Path) -> Option<String> {
    use std::io::Write as _;
    let mut args = vec!["ls-tree", "HEAD", "--"];
    args.extend(CODE);
    let listing = git(root, &args)?;
    let mut child = Command::new("git")
        .args(["hash-object", "--stdin"])
        .current_dir(root)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .ok()?;
    child.stdin.take()?.write_all(listing.as_bytes()).ok()?;
    let out = child.wait_with_output().ok()?;
    let hash = String::from_utf8_lossy(&out.stdout).trim().chars().take(12).collect::<String>();
    if !out.status.success() || hash.is_empty() {
        return None;
    }
    let mut status = vec!["status", "--porcelain", "--"];
    status.extend(CODE);
    let dirty = git(root, &status).is_some_and(|s| !s.is_empty());
    Some(if dirty { format!("{hash}-dirty") } else { hash })
}

/// The paths that make up the code (see [`code_id`]).
const CODE: [&str; 9] = ["Cargo.toml", "Cargo.lock", "core", "proto", "client", "server", "migrations", "sim/src", "sim/Cargo.toml"];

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
                for d in CODE {
                    watch(&root.join(d));
                }
                println!("cargo:rustc-env=CAIRN_CODE_ID={}", code_id(&root).unwrap_or_else(|| "unknown".to_string()));
            } else {
                println!("cargo:rustc-env=CAIRN_CODE_ID=unknown");
            }
            let dirty = git(&manifest, &["status", "--porcelain"]).is_some_and(|s| !s.is_empty());
            if dirty { format!("{hash}-dirty") } else { hash }
        }
        _ => {
            println!("cargo:rustc-env=CAIRN_CODE_ID=unknown");
            "unknown".to_string()
        }
    };
    println!("cargo:rustc-env=CAIRN_GIT_COMMIT={commit}");
}
