//! LLaVA: `llava.json`, one conversation a record.

use serde_json::{Value, json};

use crate::generate::record::QaRecord;

/// LLaVA's layout: one `<image>` line per camera before the question.
pub struct Llava;

impl super::TrainerLayout for Llava {
    fn records_file(&self) -> (&'static str, bool) {
        ("llava.json", false)
    }

    fn keeps_record_paths(&self) -> bool {
        true
    }

    fn item(&self, r: &QaRecord, images: Vec<String>, _sizes: &[(u32, u32)]) -> Value {
        let prefix = "<image>\n".repeat(images.len());
        json!({
            "id": r.id,
            "image": images,
            "conversations": [
                {"from": "human", "value": format!("{prefix}{}", r.question)},
                {"from": "gpt", "value": r.answer},
            ],
        })
    }
}
