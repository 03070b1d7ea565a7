//! The module graph has no cycle: no file of `src/` depends, through `crate::` or `super::`
//! paths in its non-test code, on a file that depends back on it (a module's own children and
//! ancestors, whose `mod.rs` re-exports them, do not count). A cycle makes "which layer is
//! this in" unanswerable; the layers are listed in README's Layout.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Module path (`sets/polytope`, `design`; "" for lib.rs) → its source file's non-test text.
fn modules(root: &Path) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).expect("src readable") {
            let path = entry.expect("entry").path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if !name.ends_with(".rs") || name.ends_with("_tests.rs") || name == "tests.rs" {
                continue;
            }
            let rel = path
                .strip_prefix(root)
                .expect("below src")
                .with_extension("");
            let rel = rel.to_string_lossy().replace('\\', "/");
            let module = match rel.as_str() {
                "lib" | "main" => String::new(),
                r => r.strip_suffix("/mod").unwrap_or(r).to_string(),
            };
            let text = std::fs::read_to_string(&path).expect("source readable");
            let code = text.split("#[cfg(test)]").next().unwrap_or("");
            let code: String = code
                .lines()
                .map(|l| l.split("//").next().unwrap_or(""))
                .collect::<Vec<_>>()
                .join("\n");
            out.insert(module, code);
        }
    }
    out
}

/// The longest prefix of `segments` that names a module.
fn resolve(mods: &BTreeMap<String, String>, segments: &[&str]) -> Option<String> {
    (1..=segments.len())
        .rev()
        .map(|k| segments[..k].join("/"))
        .find(|p| mods.contains_key(p))
}

fn related(a: &str, b: &str) -> bool {
    a.is_empty()
        || b.is_empty()
        || a.starts_with(&format!("{b}/"))
        || b.starts_with(&format!("{a}/"))
}

#[test]
fn no_module_depends_on_a_module_that_depends_on_it() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mods = modules(&root);
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (module, code) in &mods {
        let here: Vec<&str> = if module.is_empty() {
            vec![]
        } else {
            module.split('/').collect()
        };
        let mut deps = BTreeSet::new();
        for (i, _) in code
            .match_indices("crate::")
            .chain(code.match_indices("super::"))
        {
            let rest = &code[i..];
            let path: String = rest
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':')
                .collect();
            let mut segs: Vec<&str> = path.split("::").filter(|s| !s.is_empty()).collect();
            let base: Vec<&str> = match segs.first() {
                Some(&"crate") => vec![],
                Some(&"super") => here[..here.len().saturating_sub(1)].to_vec(),
                _ => continue,
            };
            segs.remove(0);
            let full: Vec<&str> = base.into_iter().chain(segs).collect();
            if let Some(target) = resolve(&mods, &full) {
                if !related(module, &target) {
                    deps.insert(target);
                }
            }
        }
        edges.insert(module.clone(), deps);
    }
    // A cycle through a module: reachable from one of its own dependencies.
    let mut cycles = Vec::new();
    for (start, deps) in &edges {
        let mut seen = BTreeSet::new();
        let mut todo: Vec<&String> = deps.iter().collect();
        while let Some(m) = todo.pop() {
            if m == start {
                cycles.push(start.clone());
                break;
            }
            if seen.insert(m.clone()) {
                todo.extend(edges.get(m).into_iter().flatten());
            }
        }
    }
    assert!(
        mods.len() > 50,
        "test setup: only {} modules read",
        mods.len()
    );
    assert!(
        cycles.is_empty(),
        "modules on a dependency cycle: {cycles:?}"
    );
}
