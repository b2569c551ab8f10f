//! The server's modules form layers (docs/architecture.md, "Inside the server"): the store at the
//! bottom, the job lifecycle above it, HTTP and the worker beside each other on top, `app` wiring
//! them. A module names only modules of its own layer or of the layers below it, and neither of the
//! two top ones names the other. This test reads every `crate::module` a source file of the server
//! names (in code and in doc links alike) and fails on any name that runs back up.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The layers, bottom first: each top-level module of `server/src` and the layer it is in.
const LAYERS: &[(&str, &[&str])] = &[
    ("store", &["store", "trace"]),
    (
        "lifecycle",
        &[
            "config",
            "sim_thread",
            "stats",
            "error",
            "access",
            "live",
            "viz",
            "state",
            "relay",
            "margins",
            "designs",
            "retention",
        ],
    ),
    ("http", &["routes", "pages", "ws"]),
    ("worker", &["worker"]),
    ("app", &["app"]),
];

/// The rank of a layer: `http` and `worker` share one, beside each other.
fn rank(layer: &str) -> usize {
    match layer {
        "store" => 0,
        "lifecycle" => 1,
        "http" | "worker" => 2,
        _ => 3,
    }
}

fn layer_of(module: &str) -> Option<&'static str> {
    LAYERS
        .iter()
        .find(|(_, mods)| mods.contains(&module))
        .map(|(layer, _)| *layer)
}

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("server/src is readable") {
        let path = entry.expect("a directory entry").path();
        if path.is_dir() {
            sources(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The top-level module a file of `src` belongs to (`None` for the crate roots).
fn module_of(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).expect("under src");
    let first = rel.components().next()?.as_os_str().to_str()?.to_string();
    let name = first.strip_suffix(".rs").unwrap_or(&first).to_string();
    (name != "lib" && name != "main").then_some(name)
}

fn ident(s: &str) -> String {
    s.trim_start()
        .chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect()
}

/// Every module named as `crate::name` or in `crate::{a, b::c}` in `text`.
fn named_modules(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut rest = text;
    while let Some(i) = rest.find("crate::") {
        let after = &rest[i + "crate::".len()..];
        // `foo_crate::x` is not a path of this crate.
        let before = rest[..i].chars().next_back();
        rest = after;
        if before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_') {
            continue;
        }
        if let Some(group) = after.strip_prefix('{') {
            // The first name of each item of the group, at its top level.
            let mut depth = 0;
            let mut item_start = true;
            for (k, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => item_start = true,
                    _ if item_start && !c.is_whitespace() => {
                        item_start = false;
                        let name = ident(&group[k..]);
                        if !name.is_empty() && name != "self" {
                            out.insert(name);
                        }
                    }
                    _ => {}
                }
            }
        } else {
            let name = ident(after);
            if !name.is_empty() {
                out.insert(name);
            }
        }
    }
    out
}

#[test]
fn no_module_names_a_layer_above_its_own() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &mut files);
    files.sort();
    let mut seen = BTreeSet::new();
    let mut wrong = Vec::new();
    for file in &files {
        let Some(module) = module_of(&src, file) else {
            continue;
        };
        let layer = layer_of(&module)
            .unwrap_or_else(|| panic!("{module} is in no layer: add it to LAYERS and the docs"));
        seen.insert(module.clone());
        let text = std::fs::read_to_string(file).expect("a source file");
        for named in named_modules(&text) {
            let Some(named_layer) = layer_of(&named) else {
                panic!(
                    "{} names crate::{named}, which is in no layer",
                    file.display()
                );
            };
            let up = rank(named_layer) > rank(layer);
            let across = rank(named_layer) == rank(layer) && named_layer != layer;
            if up || across {
                wrong.push(format!(
                    "{} ({layer}) names crate::{named} ({named_layer})",
                    file.strip_prefix(&src).unwrap_or(file).display()
                ));
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "imports that run back up:\n{}",
        wrong.join("\n")
    );
    // Every module of the table exists, so the table stays the tree's.
    for (_, mods) in LAYERS {
        for m in *mods {
            assert!(
                seen.contains(*m),
                "LAYERS names {m}, which server/src does not have"
            );
        }
    }
}

#[test]
fn the_reader_finds_crate_paths_and_only_them() {
    let names = named_modules(
        "use crate::store::Store;\n/// See [`crate::live::Hub`].\nlet x = my_crate::y; crate::app;\n\
         use crate::{pages, worker::{a, b}, ws};",
    );
    assert_eq!(
        names.into_iter().collect::<Vec<_>>(),
        ["app", "live", "pages", "store", "worker", "ws"]
    );
}
