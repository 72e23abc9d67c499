//! Parquet shards: one row per record, the images embedded.
//!
//! Columns: `id`, `task`, `sample_token`, `scene`, `timestamp` (int64, µs),
//! `question`, `answer`, `target` (the record's target as JSON text),
//! `record` (the whole `qa.jsonl` record as JSON text), `images` (a list of
//! `{bytes, path}` structs: Hugging Face `datasets`' `Image` feature, `path`
//! being the record's own image path) and `messages` (LLaMA-Factory's
//! ShareGPT turns, as `sharegpt.json` has them). The schema carries
//! `datasets`' feature declaration (its `huggingface` metadata key), so
//! `load_dataset("parquet", ...)` gives `images` as a list of images. Row
//! groups hold at most [`ROWS_PER_GROUP`] rows or about [`GROUP_BYTES`];
//! columns are not compressed (the images are JPEGs already) and carry no
//! statistics (a JPEG's min/max would be the JPEG).

use std::path::Path;
use std::sync::Arc;

use arrow_array::{
    ArrayRef, BinaryArray, Int64Array, ListArray, RecordBatch, StringArray, StructArray,
};
use arrow_schema::{DataType, Field, Fields, Schema, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::file::properties::{EnabledStatistics, WriterProperties};

use super::{PARQUET_DIR, ShardEntry, ShardSample, shard_file};
use crate::output::{AtomicFile, OutputError};

/// The most rows a row group holds.
pub const ROWS_PER_GROUP: usize = 100;

/// A row group is closed once its rows hold this many bytes.
pub const GROUP_BYTES: u64 = 128 * 1024 * 1024;

/// Bytes a sample adds to a file, at most: every byte of its values (the
/// images, the texts, the target and the record as JSON, the ShareGPT turns)
/// with PLAIN encoding's 4-byte length of each, and room for its levels.
pub fn sample_size(s: &ShardSample) -> u64 {
    let r = &s.record;
    let images: usize = s.images.iter().map(|b| b.len() + 4).sum();
    let paths: usize = r.images.iter().map(|i| i.path.len() + 4).sum();
    let target = serde_json::to_string(&r.target).map_or(0, |t| t.len());
    let record = serde_json::to_string(r).map_or(0, |t| t.len());
    let turns: usize = super::super::layouts::sharegpt::messages(r)
        .iter()
        .map(|(role, content)| role.len() + content.len() + 8)
        .sum();
    let texts = r.id.len()
        + r.task.code().len()
        + r.sample_token.len()
        + r.scene.len()
        + r.question.len()
        + r.answer.len()
        + target
        + record;
    (images + paths + turns + texts + 9 * 4 + 8 + 256) as u64
}

/// Room kept for what a file holds beyond its rows, at most: the footer
/// (the schema with its metadata, and each row group's column chunks) and
/// the page headers, for a file of `groups` row groups.
pub fn overhead_size(groups: usize) -> u64 {
    16 * 1024 + 4 * 1024 * groups as u64
}

/// Every field is nullable, as `datasets` declares its features (none is null).
fn string(name: &str) -> Field {
    Field::new(name, DataType::Utf8, true)
}

fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

fn message_fields() -> Fields {
    Fields::from(vec![string("role"), string("content")])
}

fn list_item(fields: Fields) -> Arc<Field> {
    Arc::new(Field::new("item", DataType::Struct(fields), true))
}

/// The columns, with `datasets`' feature declaration as schema metadata.
fn schema() -> SchemaRef {
    // Written out in the columns' order (a serde_json object would sort the
    // keys, and `datasets` takes a feature only where its Arrow type is the
    // column's, struct field order included).
    let text = r#"{"dtype":"string","_type":"Value"}"#;
    let features: Vec<(&str, String)> = vec![
        ("id", text.into()),
        ("task", text.into()),
        ("sample_token", text.into()),
        ("scene", text.into()),
        ("timestamp", r#"{"dtype":"int64","_type":"Value"}"#.into()),
        ("question", text.into()),
        ("answer", text.into()),
        ("target", text.into()),
        ("record", text.into()),
        (
            "images",
            r#"{"feature":{"_type":"Image"},"_type":"List"}"#.into(),
        ),
        (
            "messages",
            format!(r#"{{"feature":{{"role":{text},"content":{text}}},"_type":"List"}}"#),
        ),
    ];
    let features: Vec<String> = features
        .iter()
        .map(|(name, v)| format!("{:?}:{v}", name))
        .collect();
    let metadata = [(
        "huggingface".to_string(),
        format!("{{\"info\":{{\"features\":{{{}}}}}}}", features.join(",")),
    )];
    let fields = vec![
        string("id"),
        string("task"),
        string("sample_token"),
        string("scene"),
        Field::new("timestamp", DataType::Int64, true),
        string("question"),
        string("answer"),
        string("target"),
        string("record"),
        Field::new("images", DataType::List(list_item(image_fields())), true),
        Field::new(
            "messages",
            DataType::List(list_item(message_fields())),
            true,
        ),
    ];
    let metadata: std::collections::BTreeMap<String, String> = metadata.into_iter().collect();
    Arc::new(Schema::new(fields).with_metadata(metadata))
}

/// One row, its texts serialised.
struct Row {
    sample: ShardSample,
    target: String,
    record: String,
}

/// One Parquet file being written.
pub struct ParquetShard {
    writer: ArrowWriter<AtomicFile>,
    file: String,
    rows: Vec<Row>,
    row_bytes: u64,
    samples: usize,
}

fn parquet_err(path: &Path, e: impl std::fmt::Display) -> OutputError {
    OutputError {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    }
}

impl ParquetShard {
    /// The `n`-th file, under `dir`/[`PARQUET_DIR`].
    pub fn create(dir: &Path, n: usize) -> Result<ParquetShard, OutputError> {
        let file = shard_file(crate::generate::layouts::Format::Parquet, n);
        let path = dir.join(&file);
        let props = WriterProperties::builder()
            .set_max_row_group_row_count(Some(ROWS_PER_GROUP))
            .set_dictionary_enabled(false)
            .set_statistics_enabled(EnabledStatistics::None)
            .build();
        let writer = ArrowWriter::try_new(AtomicFile::create(&path)?, schema(), Some(props))
            .map_err(|e| parquet_err(&path, e))?;
        Ok(ParquetShard {
            writer,
            file,
            rows: Vec::new(),
            row_bytes: 0,
            samples: 0,
        })
    }

    /// Samples written to this file.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// The most bytes this file takes if closed after one more sample of
    /// `size` bytes ([`sample_size`]): what is written, the rows held for
    /// the next row group with the new one, and the room for the footer of
    /// its row groups ([`overhead_size`]).
    pub fn bytes_with(&self, size: u64) -> u64 {
        // The rows held and the new one are at most one more row group.
        let groups = self.writer.flushed_row_groups().len() + 1;
        self.writer.bytes_written() as u64 + self.row_bytes + size + overhead_size(groups)
    }

    fn path(&self) -> &Path {
        &self.writer.inner().path
    }

    /// Add a row; a full row group is written out.
    pub fn append(&mut self, sample: ShardSample) -> Result<(), OutputError> {
        let target = serde_json::to_string(&sample.record.target)
            .map_err(|e| parquet_err(self.path(), e))?;
        let record =
            serde_json::to_string(&sample.record).map_err(|e| parquet_err(self.path(), e))?;
        let size = sample_size(&sample);
        self.rows.push(Row {
            sample,
            target,
            record,
        });
        self.row_bytes += size;
        self.samples += 1;
        if self.rows.len() >= ROWS_PER_GROUP || self.row_bytes >= GROUP_BYTES {
            self.write_group()?;
        }
        Ok(())
    }

    fn write_group(&mut self) -> Result<(), OutputError> {
        if self.rows.is_empty() {
            return Ok(());
        }
        let batch = batch(&self.rows).map_err(|e| parquet_err(self.path(), e))?;
        self.writer
            .write(&batch)
            .and_then(|()| self.writer.flush())
            .map_err(|e| parquet_err(&self.writer.inner().path, e))?;
        self.rows.clear();
        self.row_bytes = 0;
        Ok(())
    }

    /// Write the last row group and the footer, and rename the file into place.
    pub fn close(mut self) -> Result<ShardEntry, OutputError> {
        self.write_group()?;
        let path = self.path().to_path_buf();
        let file = self
            .writer
            .into_inner()
            .map_err(|e| parquet_err(&path, e))?;
        file.commit()?;
        let bytes = std::fs::metadata(&path)
            .map_err(|source| OutputError {
                path: path.clone(),
                source,
            })?
            .len();
        Ok(ShardEntry {
            file: self.file,
            samples: self.samples,
            bytes,
        })
    }
}

/// A list column of structs of `fields`: the structs' `columns`, cut into
/// rows of `lengths` structs each.
fn list_of_structs(
    fields: Fields,
    columns: Vec<ArrayRef>,
    lengths: impl IntoIterator<Item = usize>,
) -> Result<ListArray, arrow_schema::ArrowError> {
    let values = StructArray::try_new(fields.clone(), columns, None)?;
    ListArray::try_new(
        list_item(fields),
        arrow_buffer::OffsetBuffer::from_lengths(lengths),
        Arc::new(values),
        None,
    )
}

/// The rows as one record batch.
fn batch(rows: &[Row]) -> Result<RecordBatch, arrow_schema::ArrowError> {
    let strings = |f: &dyn Fn(&Row) -> &str| -> ArrayRef {
        Arc::new(StringArray::from_iter_values(rows.iter().map(f)))
    };
    let images = {
        let lengths = rows.iter().map(|r| r.sample.images.len());
        let bytes = BinaryArray::from_iter_values(
            rows.iter()
                .flat_map(|r| r.sample.images.iter().map(|b| b.as_ref())),
        );
        let paths = StringArray::from_iter_values(
            rows.iter()
                .flat_map(|r| r.sample.record.images.iter().map(|i| i.path.as_str())),
        );
        list_of_structs(
            image_fields(),
            vec![Arc::new(bytes), Arc::new(paths)],
            lengths,
        )?
    };
    let messages = {
        let turns: Vec<[(&str, String); 2]> = rows
            .iter()
            .map(|r| super::super::layouts::sharegpt::messages(&r.sample.record))
            .collect();
        let roles = StringArray::from_iter_values(turns.iter().flatten().map(|(role, _)| *role));
        let contents =
            StringArray::from_iter_values(turns.iter().flatten().map(|(_, c)| c.as_str()));
        let lengths = turns.iter().map(|t| t.len());
        list_of_structs(
            message_fields(),
            vec![Arc::new(roles), Arc::new(contents)],
            lengths,
        )?
    };
    let columns: Vec<ArrayRef> = vec![
        strings(&|r| &r.sample.record.id),
        strings(&|r| r.sample.record.task.code()),
        strings(&|r| &r.sample.record.sample_token),
        strings(&|r| &r.sample.record.scene),
        Arc::new(Int64Array::from_iter_values(
            rows.iter().map(|r| r.sample.record.timestamp_us),
        )),
        strings(&|r| &r.sample.record.question),
        strings(&|r| &r.sample.record.answer),
        strings(&|r| &r.target),
        strings(&|r| &r.record),
        Arc::new(images),
        Arc::new(messages),
    ];
    RecordBatch::try_new(schema(), columns)
}

/// LLaMA-Factory's `dataset_info.json`: the ShareGPT columns of the files under [`PARQUET_DIR`].
pub fn write_registration(dir: &Path) -> Result<(), OutputError> {
    let path = dir.join(super::super::layouts::sharegpt::REGISTRATION_FILE);
    let value = super::super::layouts::sharegpt::registration(PARQUET_DIR);
    crate::output::write_json(&path, &value)
}
