//! LLaMA-Factory's ShareGPT: `sharegpt.json` with its `dataset_info.json`.

use std::path::Path;

use serde_json::{Value, json};

use crate::generate::record::QaRecord;

/// LLaMA-Factory's ShareGPT layout: `messages` and `images` columns.
pub struct Sharegpt;

/// The name the trainer registrations use for the dataset.
pub const DATASET_NAME: &str = "saqa";

/// LLaMA-Factory's registration file (`sharegpt` and `parquet` runs).
pub const REGISTRATION_FILE: &str = "dataset_info.json";

/// LLaMA-Factory's ShareGPT messages of a record, as (role, content): the
/// user turn (one `<image>` tag per image, then the question) and the
/// assistant's (the answer).
pub fn messages(r: &QaRecord) -> [(&'static str, String); 2] {
    [
        (
            "user",
            format!("{}{}", super::image_tags(r, ""), r.question),
        ),
        ("assistant", r.answer.clone()),
    ]
}

/// LLaMA-Factory's `dataset_info.json` entry for records with ShareGPT
/// `messages` and `images` columns in `file_name` (a file or a folder).
pub fn registration(file_name: &str) -> Value {
    json!({ DATASET_NAME: {
        "file_name": file_name,
        "formatting": "sharegpt",
        "columns": {"messages": "messages", "images": "images"},
        "tags": {
            "role_tag": "role", "content_tag": "content",
            "user_tag": "user", "assistant_tag": "assistant",
        },
    }})
}

impl super::TrainerLayout for Sharegpt {
    fn records_file(&self) -> (&'static str, bool) {
        ("sharegpt.json", false)
    }

    fn item(&self, r: &QaRecord, images: &[String], _sizes: &[(u32, u32)]) -> Value {
        let [(user, question), (assistant, answer)] = messages(r);
        json!({
            "messages": [
                {"role": user, "content": question},
                {"role": assistant, "content": answer},
            ],
            "images": images,
        })
    }

    fn registration(
        &self,
        _out: &Path,
        _image_root: &Path,
        _records: usize,
    ) -> std::io::Result<Option<(&'static str, Value)>> {
        Ok(Some((
            REGISTRATION_FILE,
            registration(self.records_file().0),
        )))
    }
}
