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

    fn item(&self, r: &QaRecord, images: &[String], _sizes: &[(u32, u32)]) -> Value {
        json!({
            "id": r.id,
            "image": images,
            "conversations": super::conversations(r),
        })
    }
}
