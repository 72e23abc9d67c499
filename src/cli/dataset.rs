//! Dataset options shared by subcommands: where the dataroot is and which
//! table version to read.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

/// `--dataroot` / `--version`.
#[derive(Debug, Clone, clap::Args)]
pub struct DatasetArgs {
    /// nuScenes dataroot (the folder holding v1.0-*/, samples/, maps/).
    /// Default: the bundled example data, fixtures/nuscenes.
    #[arg(long)]
    pub dataroot: Option<PathBuf>,
    /// Table folder under the dataroot, e.g. v1.0-trainval. Default: the only
    /// folder there that holds a sample.json.
    #[arg(long)]
    pub version: Option<String>,
}

/// A dataroot and version that exist.
#[derive(Debug, Clone)]
pub struct Dataset {
    pub dataroot: PathBuf,
    pub version: String,
}

/// The bundled example data: `fixtures/nuscenes` under the current folder, or
/// under the source checkout this binary was built from.
pub fn bundled_dataroot() -> PathBuf {
    let here = PathBuf::from("fixtures/nuscenes");
    if here.is_dir() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/nuscenes")
}

impl DatasetArgs {
    pub fn resolve(&self) -> anyhow::Result<Dataset> {
        let dataroot = self.dataroot.clone().unwrap_or_else(bundled_dataroot);
        if !dataroot.is_dir() {
            bail!("dataroot {} is not a folder", dataroot.display());
        }
        let version = match &self.version {
            Some(v) => v.clone(),
            None => {
                let mut found: Vec<String> = std::fs::read_dir(&dataroot)
                    .with_context(|| format!("reading {}", dataroot.display()))?
                    .filter_map(Result::ok)
                    .filter(|e| e.path().join("sample.json").is_file())
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .collect();
                found.sort();
                match found.as_slice() {
                    [one] => one.clone(),
                    [] => bail!(
                        "{}: no table folder with a sample.json (pass --version)",
                        dataroot.display()
                    ),
                    many => bail!(
                        "{}: several table folders ({}); pass --version",
                        dataroot.display(),
                        many.join(", ")
                    ),
                }
            }
        };
        Ok(Dataset { dataroot, version })
    }
}
