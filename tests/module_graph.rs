//! The module graph is one-way: every `crate::m` a module names (outside
//! comments) is a module of a lower layer, as the note at the top of lib.rs
//! says.

use std::path::{Path, PathBuf};

/// The modules, lowest first: each may import only the ones before it.
const ORDER: [&str; 21] = [
    "geometry",
    "files",
    "seed",
    "json_location",
    "output",
    "scene",
    "nuscenes",
    "openlane",
    "splits",
    "source",
    "tasks",
    "render",
    "generate",
    "bench",
    "eval",
    "loader",
    "show",
    "gallery",
    "synth",
    "model",
    "cli",
];

/// Items of the crate root every module may use.
const ROOT_ITEMS: [&str; 1] = ["error_message"];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The `crate::x` names in a file's code (comments left out), with line numbers.
fn crate_imports(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let code = match line.find("//") {
            Some(c) => &line[..c],
            None => line,
        };
        let mut rest = code;
        while let Some(at) = rest.find("crate::") {
            let after = &rest[at + "crate::".len()..];
            let name: String = after
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            out.push((i + 1, name));
            rest = after;
        }
    }
    out
}

#[test]
fn no_module_imports_one_above_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files.sort();
    let rank = |m: &str| ORDER.iter().position(|o| *o == m);
    let mut wrong = Vec::new();
    let mut seen = 0;
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        let first = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy();
        let module = first.trim_end_matches(".rs").to_string();
        if module == "lib" || module == "main" {
            continue;
        }
        let own = rank(&module)
            .unwrap_or_else(|| panic!("src/{module} is not in ORDER: place it in the layers"));
        for (line, name) in crate_imports(&std::fs::read_to_string(f).unwrap()) {
            seen += 1;
            if name == module || ROOT_ITEMS.contains(&name.as_str()) {
                continue;
            }
            match rank(&name) {
                Some(r) if r < own => {}
                Some(_) => wrong.push(format!(
                    "src/{}:{line}: {module} imports {name}, a module above it",
                    rel.display()
                )),
                None => wrong.push(format!(
                    "src/{}:{line}: crate::{name} is neither a module in ORDER nor a root item",
                    rel.display()
                )),
            }
        }
    }
    assert!(
        seen > 100,
        "found only {seen} crate:: paths: the scan is broken"
    );
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}
