//! The one list of the output layouts: each line gives a layout's
//! `--format` name, its [`Format`] variant and what it writes, and drives the
//! enum, [`Format::ALL`], [`Format::name`], [`Format::NAMES`] and
//! [`Format::kind`]. Adding a trainer layout is its file and one line here.

use super::FormatKind;

macro_rules! formats {
    ($($(#[$meta:meta])* $name:literal => $variant:ident, $kind:ident $(($module:ident :: $ty:ident))?;)*) => {
        /// Output layout: `qa.jsonl` always (typed targets, for evaluation),
        /// and the records again in a trainer's layout or in shards.
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub enum Format {
            $($(#[$meta])* $variant,)*
        }

        impl Format {
            /// Every layout, in `--format` order.
            pub const ALL: [Format; [$($name),*].len()] = [$(Format::$variant),*];

            /// Every layout's `--format` name, in `--format` order.
            pub const NAMES: [&'static str; Format::ALL.len()] = [$($name),*];

            /// The `--format` name: jsonl, llava, sharegpt, internvl, qwen, webdataset, parquet.
            pub const fn name(self) -> &'static str {
                match self {
                    $(Format::$variant => $name,)*
                }
            }

            /// What the layout writes beside `qa.jsonl`.
            pub fn kind(self) -> FormatKind {
                match self {
                    $(Format::$variant => FormatKind::$kind $((&super::$module::$ty))?,)*
                }
            }
        }
    };
}

formats! {
    /// `qa.jsonl` only.
    "jsonl" => Jsonl, Records;
    /// And `llava.json` (LLaVA's conversation list).
    "llava" => Llava, Trainer(llava::Llava);
    /// And `sharegpt.json` with `dataset_info.json` (LLaMA-Factory).
    "sharegpt" => Sharegpt, Trainer(sharegpt::Sharegpt);
    /// And `internvl.jsonl` with `internvl_meta.json` (InternVL).
    "internvl" => Internvl, Trainer(internvl::Internvl);
    /// And `qwen.json` (Qwen-VL's fine-tuning annotation list).
    "qwen" => Qwen, Trainer(qwen::Qwen);
    /// And WebDataset tar shards with `saqa-index.json`, holding the images
    /// instead of `images/` (see [`shards`](crate::generate::shards)).
    "webdataset" => Webdataset, Shards;
    /// And Parquet shards under `data/` with `saqa-index.json` and
    /// `dataset_info.json`, holding the images instead of `images/` (cargo
    /// feature `parquet`; see [`shards`](crate::generate::shards)).
    "parquet" => Parquet, Shards;
}
