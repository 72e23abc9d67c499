//! Question and answer phrasings, loaded from `templates/<TASK>.json` and
//! checked against what each task fills before any sample is made.
//!
//! A file: `{"task": "SP-02", "questions": ["...{camera}..."], "answers":
//! {"answer": ["..."]}}`. Slots are `{name}`; `{{` and `}}` are literal
//! braces. Every template of a task must use exactly the slots the task
//! declares for it (none unknown, none missing): a question without its
//! numbers cannot be answered, and a slot nobody fills is a typo. The first
//! question is the paper's phrasing; the generator picks one per pair by seed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::registry::BUNDLED;
use super::{TaskId, TemplateSpec, registry};

/// A templates file that cannot be read or does not fit its task.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", file.display())]
pub struct TemplateError {
    /// The file (`templates/<TASK>.json` for the bundled ones).
    pub file: PathBuf,
    /// What is wrong with it.
    pub message: String,
}

#[derive(Debug, Clone, PartialEq)]
enum Part {
    Text(String),
    Slot(String),
}

/// One phrasing with its slots.
#[derive(Debug, Clone, PartialEq)]
pub struct Template {
    parts: Vec<Part>,
}

impl Template {
    /// One phrasing: `{name}` is a slot (ASCII letters, digits, `_`), `{{` and `}}` are literal
    /// braces; the error says what is malformed.
    pub fn parse(text: &str) -> Result<Template, String> {
        let mut parts = Vec::new();
        let mut lit = String::new();
        let mut chars = text.chars().peekable();
        while let Some(c) = chars.next() {
            match c {
                '{' if chars.peek() == Some(&'{') => {
                    chars.next();
                    lit.push('{');
                }
                '}' if chars.peek() == Some(&'}') => {
                    chars.next();
                    lit.push('}');
                }
                '{' => {
                    let mut name = String::new();
                    loop {
                        match chars.next() {
                            Some('}') => break,
                            Some(ch) if ch.is_ascii_alphanumeric() || ch == '_' => name.push(ch),
                            Some(ch) => {
                                return Err(format!(
                                    "unexpected {ch:?} in a slot name after {{{name}"
                                ));
                            }
                            None => return Err(format!("unclosed slot {{{name}")),
                        }
                    }
                    if name.is_empty() {
                        return Err("empty slot {}".into());
                    }
                    if !lit.is_empty() {
                        parts.push(Part::Text(std::mem::take(&mut lit)));
                    }
                    parts.push(Part::Slot(name));
                }
                '}' => return Err("a lone }; write }} for a literal brace".into()),
                c => lit.push(c),
            }
        }
        if !lit.is_empty() {
            parts.push(Part::Text(lit));
        }
        Ok(Template { parts })
    }

    /// Slot names, sorted and deduplicated.
    pub fn slots(&self) -> Vec<&str> {
        let mut s: Vec<&str> = self
            .parts
            .iter()
            .filter_map(|p| {
                if let Part::Slot(n) = p {
                    Some(n.as_str())
                } else {
                    None
                }
            })
            .collect();
        s.sort();
        s.dedup();
        s
    }

    /// The text with slots filled. Slots were checked at load, so every one is present.
    pub fn fill(&self, values: &BTreeMap<&'static str, String>) -> String {
        let mut out = String::new();
        for p in &self.parts {
            match p {
                Part::Text(t) => out.push_str(t),
                Part::Slot(name) => {
                    out.push_str(values.get(name.as_str()).map_or("", String::as_str))
                }
            }
        }
        out
    }
}

/// The phrasings of one task.
#[derive(Debug, Clone)]
pub struct TaskTemplates {
    pub questions: Vec<Template>,
    /// Answer form (e.g. "answer", "none") -> phrasings.
    pub answers: BTreeMap<String, Vec<Template>>,
}

/// The phrasings of all eight tasks.
#[derive(Debug, Clone)]
pub struct Templates {
    by_task: BTreeMap<TaskId, TaskTemplates>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    task: String,
    questions: Vec<String>,
    answers: BTreeMap<String, Vec<String>>,
}

impl Templates {
    /// The templates shipped with saqa.
    pub fn bundled() -> Result<Templates, TemplateError> {
        let files: Vec<(PathBuf, String)> = BUNDLED
            .iter()
            .map(|(name, text)| (Path::new("templates").join(name), text.to_string()))
            .collect();
        Self::from_files(files)
    }

    /// `DIR/<TASK>.json` for each of the eight tasks.
    pub fn load_dir(dir: &Path) -> Result<Templates, TemplateError> {
        let mut files = Vec::new();
        for id in TaskId::ALL {
            let file = dir.join(format!("{}.json", id.code()));
            let text = std::fs::read_to_string(&file).map_err(|e| TemplateError {
                file: file.clone(),
                message: format!("{e} (a templates folder holds one <TASK>.json per task)"),
            })?;
            files.push((file, text));
        }
        Self::from_files(files)
    }

    fn from_files(files: Vec<(PathBuf, String)>) -> Result<Templates, TemplateError> {
        let mut by_task = BTreeMap::new();
        for (file, text) in files {
            let err = |message: String| TemplateError {
                file: file.clone(),
                message,
            };
            let raw: RawFile = serde_json::from_str(&text)
                .map_err(|e| err(format!("line {} column {}: {e}", e.line(), e.column())))?;
            let id = TaskId::from_code(&raw.task)
                .ok_or_else(|| err(format!("unknown task {:?}", raw.task)))?;
            let spec = registry::task(id).templates();
            let parsed = check(&raw, &spec).map_err(err)?;
            if by_task.insert(id, parsed).is_some() {
                return Err(err(format!("{} appears twice", raw.task)));
            }
        }
        for id in TaskId::ALL {
            if !by_task.contains_key(&id) {
                return Err(TemplateError {
                    file: PathBuf::from("templates"),
                    message: format!("no templates for {}", id.code()),
                });
            }
        }
        Ok(Templates { by_task })
    }

    /// The phrasings of task `id` (every task has them).
    pub fn of(&self, id: TaskId) -> &TaskTemplates {
        // Construction guarantees all eight.
        &self.by_task[&id]
    }
}

fn check(raw: &RawFile, spec: &TemplateSpec) -> Result<TaskTemplates, String> {
    let parse_all =
        |what: &str, texts: &[String], slots: &[&str]| -> Result<Vec<Template>, String> {
            if texts.is_empty() {
                return Err(format!("{what}: needs at least one template"));
            }
            let mut want: Vec<&str> = slots.to_vec();
            want.sort();
            texts
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let tpl = Template::parse(t).map_err(|e| format!("{what}[{i}]: {e}"))?;
                let have = tpl.slots();
                if let Some(bad) = have.iter().find(|s| !want.contains(s)) {
                    return Err(format!(
                        "{what}[{i}]: slot {{{bad}}} is not one {} fills here (it fills: {})",
                        raw.task,
                        if want.is_empty() {
                            "none".to_string()
                        } else {
                            want.join(", ")
                        }
                    ));
                }
                if let Some(missing) = want.iter().find(|s| !have.contains(s)) {
                    return Err(format!(
                        "{what}[{i}]: slot {{{missing}}} is missing; every phrasing must carry it"
                    ));
                }
                Ok(tpl)
            })
            .collect()
        };
    let questions = parse_all("questions", &raw.questions, spec.question_slots)?;
    let mut answers = BTreeMap::new();
    for (form, slots) in spec.answer_forms {
        let texts = raw
            .answers
            .get(*form)
            .ok_or_else(|| format!("answers: missing form {form:?}"))?;
        answers.insert(
            form.to_string(),
            parse_all(&format!("answers.{form}"), texts, slots)?,
        );
    }
    if let Some(extra) = raw
        .answers
        .keys()
        .find(|k| !spec.answer_forms.iter().any(|(f, _)| f == k))
    {
        return Err(format!(
            "answers: {} has no answer form {extra:?}",
            raw.task
        ));
    }
    Ok(TaskTemplates { questions, answers })
}
