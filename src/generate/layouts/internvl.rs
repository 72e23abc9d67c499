//! InternVL: `internvl.jsonl` with its meta file, `internvl_meta.json`.

use std::path::Path;

use serde_json::{Value, json};

use crate::files::lexical_absolute;
use crate::generate::record::QaRecord;

/// InternVL's layout: JSON Lines with every image's size.
pub struct Internvl;

impl super::TrainerLayout for Internvl {
    fn records_file(&self) -> (&'static str, bool) {
        ("internvl.jsonl", true)
    }

    fn needs_sizes(&self) -> bool {
        true
    }

    fn item(&self, r: &QaRecord, images: &[String], sizes: &[(u32, u32)]) -> Value {
        json!({
            "id": r.id,
            "image": images,
            "width_list": sizes.iter().map(|s| s.0).collect::<Vec<_>>(),
            "height_list": sizes.iter().map(|s| s.1).collect::<Vec<_>>(),
            "conversations": super::conversations(r),
        })
    }

    fn registration(
        &self,
        out: &Path,
        image_root: &Path,
        records: usize,
    ) -> std::io::Result<Option<(&'static str, Value)>> {
        let root = image_root.to_string_lossy();
        Ok(Some((
            "internvl_meta.json",
            json!({ super::sharegpt::DATASET_NAME: {
                "root": format!("{}/", root.trim_end_matches('/')),
                "annotation": lexical_absolute(out)?.join(self.records_file().0).to_string_lossy(),
                "data_augment": false,
                "repeat_time": 1,
                "length": records,
            }}),
        )))
    }
}
