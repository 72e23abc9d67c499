//! Every repository path the prose names exists: the README, the fixtures'
//! README, the book, and the comments of the Rust and Python sources. A path
//! is a token that starts with one of the repository's top-level folders
//! (`src/`, `crates/`, `docs/`, ...); it is looked up from the repository's
//! root, or from the folder of the file naming it (an mdBook `{{#include}}`).

use std::path::{Path, PathBuf};

/// The top-level folders whose paths the prose names.
const ROOTS: [&str; 10] = [
    "src/",
    "crates/",
    "python/",
    "scripts/",
    "docs/",
    "tests/",
    "examples/",
    "fixtures/",
    "templates/",
    ".ci/",
];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn files(dir: &Path, ext: &str, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        let name = e.file_name();
        if name == "target" || name.to_string_lossy().starts_with('.') {
            continue;
        }
        if p.is_dir() {
            files(&p, ext, out);
        } else if p.extension().is_some_and(|x| x == ext) {
            out.push(p);
        }
    }
}

/// The prose of a file: all of a Markdown file, the comment lines of a Rust
/// file, the comment and docstring lines of a Python file.
fn prose(path: &Path) -> Vec<(usize, String)> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    let mut in_docstring = false;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim_start();
        let keep = match ext {
            "md" => true,
            "rs" => t.starts_with("//"),
            "py" => {
                let quotes = t.matches("\"\"\"").count();
                let keep = in_docstring || quotes > 0 || t.starts_with('#');
                if quotes % 2 == 1 {
                    in_docstring = !in_docstring;
                }
                keep
            }
            _ => false,
        };
        if keep {
            out.push((i + 1, line.to_string()));
        }
    }
    out
}

/// The repository paths a line names.
fn paths_in(line: &str) -> Vec<String> {
    let path_char = |c: char| c.is_ascii_alphanumeric() || "_./-".contains(c);
    let mut out = Vec::new();
    for (at, _) in line.char_indices() {
        let rest = &line[at..];
        if !ROOTS.iter().any(|r| rest.starts_with(r)) {
            continue;
        }
        if line[..at].chars().next_back().is_some_and(path_char) {
            continue;
        }
        let token: String = rest.chars().take_while(|c| path_char(*c)).collect();
        let token = token.trim_end_matches(['.', '-']);
        out.push(token.trim_end_matches('/').to_string());
    }
    out
}

#[test]
fn every_repository_path_the_prose_names_exists() {
    let root = root();
    let mut sources = vec![root.join("README.md"), root.join("fixtures/README.md")];
    files(&root.join("docs/src"), "md", &mut sources);
    for dir in ["src", "crates", "tests", "python/src", "examples"] {
        files(&root.join(dir), "rs", &mut sources);
    }
    files(&root.join("python/saqa"), "py", &mut sources);
    files(&root.join("python/tests"), "py", &mut sources);
    let mut missing = Vec::new();
    let mut named = 0;
    for file in &sources {
        for (line, text) in prose(file) {
            for p in paths_in(&text) {
                named += 1;
                let here = file.parent().unwrap_or(&root).join(&p);
                if !root.join(&p).exists() && !here.exists() {
                    let shown = file
                        .strip_prefix(&root)
                        .unwrap_or(file)
                        .display()
                        .to_string();
                    missing.push(format!("{shown}:{line}: {p}"));
                }
            }
        }
    }
    assert!(named > 100, "only {named} paths found: the scan is broken");
    assert!(
        missing.is_empty(),
        "paths named that do not exist:\n{}",
        missing.join("\n")
    );
}

#[test]
fn a_path_is_read_to_its_end_and_a_sentence_stop_is_not_part_of_it() {
    assert_eq!(
        paths_in("see `src/eval/grounding.rs`, and docs/src/model.md."),
        ["src/eval/grounding.rs", "docs/src/model.md"]
    );
    assert_eq!(
        paths_in("the folder tests/common/ holds it"),
        ["tests/common"]
    );
    // Inside another path: not a repository path of its own.
    assert!(paths_in("crates/saqa-cli/src/main.rs").len() == 1);
    assert!(paths_in("a/src/x.rs and foo_tests/y").is_empty());
}
