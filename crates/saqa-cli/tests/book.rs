//! The book's Getting-started chapter runs: every `sh` block of
//! `docs/src/getting-started.md`, in order, in one fresh folder, with the
//! `saqa` built here first on the PATH; each `text` block right after one
//! lists lines its output must contain. The page is the test's script, so
//! the two cannot drift apart.

use crate::common;

use std::path::Path;
use std::process::Command;

/// A fenced block of the chapter: its info string and its text.
struct Block {
    lang: String,
    text: String,
    line: usize,
}

fn blocks(markdown: &str) -> Vec<Block> {
    let mut out = Vec::new();
    let mut open: Option<Block> = None;
    for (i, line) in markdown.lines().enumerate() {
        match (&mut open, line.strip_prefix("```")) {
            (None, Some(lang)) => {
                open = Some(Block {
                    lang: lang.trim().to_string(),
                    text: String::new(),
                    line: i + 1,
                })
            }
            (Some(_), Some("")) => out.push(open.take().unwrap()),
            (Some(b), _) => {
                b.text.push_str(line);
                b.text.push('\n');
            }
            (None, None) => {}
        }
    }
    assert!(open.is_none(), "an unclosed code block");
    out
}

#[test]
fn getting_started_commands_run_and_print_what_the_page_shows() {
    let page_path = common::repo_root().join("docs/src/getting-started.md");
    let page = std::fs::read_to_string(&page_path).unwrap();
    let blocks = blocks(&page);
    let bin_dir = Path::new(env!("CARGO_BIN_EXE_saqa")).parent().unwrap();
    let path = format!(
        "{}:{}",
        bin_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let work = tempfile::tempdir().unwrap();
    let mut ran = 0;
    let mut checked = 0;
    let mut last_output: Option<(usize, String)> = None;
    for b in &blocks {
        match b.lang.as_str() {
            "sh" => {
                let out = Command::new("bash")
                    .args(["-euo", "pipefail", "-c", &b.text])
                    .current_dir(work.path())
                    .env("PATH", &path)
                    .output()
                    .unwrap();
                let text = format!(
                    "{}{}",
                    String::from_utf8_lossy(&out.stdout),
                    String::from_utf8_lossy(&out.stderr)
                );
                assert!(
                    out.status.success(),
                    "getting-started.md:{}: the block failed:\n{}\n{text}",
                    b.line,
                    b.text
                );
                ran += 1;
                last_output = Some((b.line, text));
            }
            "text" => {
                // Only a text block right after a command block is its output.
                if let Some((line, output)) = last_output.take() {
                    for want in b.text.lines().map(str::trim).filter(|l| !l.is_empty()) {
                        assert!(
                            output.contains(want),
                            "getting-started.md:{}: the block at line {line} did not print {want:?}; it printed:\n{output}",
                            b.line
                        );
                        checked += 1;
                    }
                }
            }
            _ => last_output = None,
        }
    }
    assert!(
        ran >= 5 && checked >= 8,
        "{ran} blocks run, {checked} lines checked: the page lost its commands"
    );
    assert!(work.path().join("saqa-gallery/index.html").is_file());
}
