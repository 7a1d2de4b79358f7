//! The workspace's layout keeps its rules: the planner core links no
//! tokio, tonic, prost or SQL, and no module of any crate imports one that
//! imports it back (directly or around a circle).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf()
}

/// `cargo tree` of one package, normal dependencies only, one crate a line.
fn tree(package: &str) -> String {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["tree", "-p", package, "-e", "normal", "--prefix", "none", "--offline"])
        .current_dir(workspace())
        .output()
        .expect("run cargo tree");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn has(tree: &str, krate: &str) -> bool {
    tree.lines().any(|l| l.split_whitespace().next() == Some(krate))
}

#[test]
fn the_core_links_no_tokio_tonic_prost_or_sql() {
    let core = tree("cairn-core");
    assert!(has(&core, "cairn-core") && has(&core, "rapier3d-f64"), "{core}");
    for banned in ["tokio", "tonic", "prost", "sqlx", "sqlx-core", "cairn-proto", "cairn-server"] {
        assert!(!has(&core, banned), "{banned} in cairn-core:\n{core}");
    }
    // The server does link them (the check can fail).
    let server = tree("cairn-server");
    for needed in ["tokio", "tonic", "prost", "sqlx", "cairn-core"] {
        assert!(has(&server, needed), "{needed} missing from cairn-server:\n{server}");
    }
}

/// A module path (`["planner", "stone"]`) of every `.rs` file under a
/// crate's `src/`, the binary roots left out.
fn modules(src: &Path) -> BTreeMap<Vec<String>, PathBuf> {
    let mut out = BTreeMap::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).expect("read src dir") {
            let p = e.expect("dir entry").path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            if p.extension().is_none_or(|x| x != "rs") {
                continue;
            }
            let rel = p.strip_prefix(src).unwrap();
            let mut parts: Vec<String> = rel.iter().map(|s| s.to_string_lossy().trim_end_matches(".rs").to_string()).collect();
            match parts.last().map(String::as_str) {
                Some("lib") if parts.len() == 1 => parts.clear(),
                Some("main") if parts.len() == 1 => continue,
                Some("mod") => {
                    parts.pop();
                }
                _ => {}
            }
            out.insert(parts, p);
        }
    }
    out
}

/// Every path a file names (in `use` trees and in code), made absolute
/// from the module it is written in (the file's, or an inline `mod` in
/// it).
struct Paths<'k> {
    known: &'k BTreeSet<Vec<String>>,
    current: Vec<String>,
    found: Vec<Vec<String>>,
}

impl Paths<'_> {
    fn record(&mut self, p: &[String]) {
        let m = &self.current;
        let abs: Vec<String> = match p.first().map(String::as_str) {
            Some("crate") => p[1..].to_vec(),
            Some("super") => {
                let mut base = m.clone();
                let mut rest = p;
                while rest.first().map(String::as_str) == Some("super") {
                    base.pop();
                    rest = &rest[1..];
                }
                [base, rest.to_vec()].concat()
            }
            Some("self") => [m.clone(), p[1..].to_vec()].concat(),
            // A child module named without a prefix (`use stone::plan`).
            Some(first) if self.known.contains(&[m.clone(), vec![first.to_string()]].concat()) => [m.clone(), p.to_vec()].concat(),
            _ => return,
        };
        self.found.push(abs);
    }
}

fn flatten(prefix: &mut Vec<String>, tree: &syn::UseTree, out: &mut Vec<Vec<String>>) {
    match tree {
        syn::UseTree::Path(p) => {
            prefix.push(p.ident.to_string());
            flatten(prefix, &p.tree, out);
            prefix.pop();
        }
        syn::UseTree::Name(n) => out.push([prefix.clone(), vec![n.ident.to_string()]].concat()),
        syn::UseTree::Rename(r) => out.push([prefix.clone(), vec![r.ident.to_string()]].concat()),
        syn::UseTree::Glob(_) => out.push(prefix.clone()),
        syn::UseTree::Group(g) => g.items.iter().for_each(|t| flatten(prefix, t, out)),
    }
}

impl<'a> syn::visit::Visit<'a> for Paths<'_> {
    fn visit_item_mod(&mut self, m: &'a syn::ItemMod) {
        self.current.push(m.ident.to_string());
        syn::visit::visit_item_mod(self, m);
        self.current.pop();
    }
    fn visit_item_use(&mut self, u: &'a syn::ItemUse) {
        let mut all = Vec::new();
        flatten(&mut Vec::new(), &u.tree, &mut all);
        all.iter().for_each(|p| self.record(p));
    }
    fn visit_path(&mut self, p: &'a syn::Path) {
        let segs: Vec<String> = p.segments.iter().map(|s| s.ident.to_string()).collect();
        self.record(&segs);
        syn::visit::visit_path(self, p);
    }
}

/// The modules `m` (of the file at `file`) depends on, resolved to the
/// longest known module prefix of each path it names.
fn edges(m: &[String], file: &Path, known: &BTreeSet<Vec<String>>) -> BTreeSet<Vec<String>> {
    let text = std::fs::read_to_string(file).expect("read source");
    let ast = syn::parse_file(&text).unwrap_or_else(|e| panic!("{} does not parse: {e}", file.display()));
    let mut paths = Paths { known, current: m.to_vec(), found: Vec::new() };
    syn::visit::Visit::visit_file(&mut paths, &ast);
    let mut out = BTreeSet::new();
    for mut abs in paths.found {
        while !abs.is_empty() && !known.contains(&abs) {
            abs.pop();
        }
        // Not the module itself (or its inline modules), and not the crate
        // root, whose re-exports name everything.
        if !abs.is_empty() && abs != m {
            out.insert(abs);
        }
    }
    out
}

/// A circle in the graph, if there is one.
fn find_circle(graph: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>) -> Option<Vec<Vec<String>>> {
    fn visit(
        n: &Vec<String>,
        graph: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        state: &mut BTreeMap<Vec<String>, u8>,
        stack: &mut Vec<Vec<String>>,
    ) -> Option<Vec<Vec<String>>> {
        state.insert(n.clone(), 1);
        stack.push(n.clone());
        for next in graph.get(n).into_iter().flatten() {
            match state.get(next).copied().unwrap_or(0) {
                1 => {
                    let from = stack.iter().position(|s| s == next).unwrap();
                    return Some([stack[from..].to_vec(), vec![next.clone()]].concat());
                }
                0 => {
                    if let Some(c) = visit(next, graph, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(n.clone(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in graph.keys() {
        if state.get(n).copied().unwrap_or(0) == 0
            && let Some(c) = visit(n, graph, &mut state, &mut Vec::new())
        {
            return Some(c);
        }
    }
    None
}

fn graph_of(src: &Path) -> BTreeMap<Vec<String>, BTreeSet<Vec<String>>> {
    let mods = modules(src);
    let known: BTreeSet<Vec<String>> = mods.keys().cloned().collect();
    mods.iter().map(|(m, f)| (m.clone(), edges(m, f, &known))).collect()
}

#[test]
fn no_module_imports_one_that_imports_it_back() {
    // The check sees a circle where there is one.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("lib.rs"), "mod a; mod b;").unwrap();
    std::fs::write(dir.path().join("a.rs"), "use crate::b::Y; pub struct X;").unwrap();
    std::fs::write(dir.path().join("b.rs"), "pub struct Y(pub super::a::X);").unwrap();
    assert!(find_circle(&graph_of(dir.path())).is_some());

    let root = workspace();
    let mut crates = 0;
    for krate in std::fs::read_dir(&root).unwrap().filter_map(Result::ok).map(|e| e.path()) {
        let src = krate.join("src");
        if !krate.join("Cargo.toml").exists() || !src.is_dir() {
            continue;
        }
        crates += 1;
        let graph = graph_of(&src);
        if let Some(c) = find_circle(&graph) {
            let names: Vec<String> = c.iter().map(|m| if m.is_empty() { "crate".into() } else { m.join("::") }).collect();
            panic!("import circle in {}: {}", krate.display(), names.join(" -> "));
        }
    }
    assert!(crates >= 4, "found only {crates} crates under {}", root.display());
}
