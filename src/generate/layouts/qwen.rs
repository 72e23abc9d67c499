//! Qwen-VL: `qwen.json`, its fine-tuning annotation list.

use serde_json::{Value, json};

use crate::generate::record::QaRecord;

/// Qwen-VL's layout: `image` and `conversations`.
pub struct Qwen;

impl super::TrainerLayout for Qwen {
    fn records_file(&self) -> (&'static str, bool) {
        ("qwen.json", false)
    }

    fn item(&self, r: &QaRecord, images: &[String], _sizes: &[(u32, u32)]) -> Value {
        json!({
            "image": images,
            "conversations": super::conversations(r),
        })
    }
}
