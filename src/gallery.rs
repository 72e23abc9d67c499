//! `saqa gallery`: a static HTML page to look at a generated run before
//! training on it. One `index.html` with its pictures beside it (`img/`), no
//! server and no script: it opens from disk.
//!
//! At the top, `saqa stats` as tables with bars (pairs per task, SP-01's
//! Yes/No balance, target objects by distance group and by class). Then, per
//! task, N pairs chosen by seed (the same N for the same run and seed): the
//! six cameras as the model sees them (prompts drawn; for a `--no-images` run
//! they are drawn here), the `saqa show` bird's-eye view of the answer, the
//! question and the answer. Pictures are small (cameras 400 px wide as JPEG,
//! the bird's-eye view 300 px as PNG) and load lazily, so a page of
//! thousands of pairs stays light.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use rand::SeedableRng;
use rayon::prelude::*;

use crate::generate::QaRecord;
use crate::generate::stats::DatasetStats;
use crate::nuscenes::NuScenes;
use crate::openlane::SubsetIndex;
use crate::output::{FolderKind, OutputFolder, write_atomic};
use crate::source::keyframe_with_lanes;
use crate::tasks::TaskId;

/// Camera thumbnails are this wide (their height keeps the aspect).
pub const THUMB_W: u32 = 400;
/// The bird's-eye view is this many pixels square.
pub const BEV_W: u32 = 300;

/// What the gallery holds.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct GallerySummary {
    /// Pairs shown.
    pub pairs: usize,
    /// Pairs shown per task.
    pub per_task: BTreeMap<TaskId, usize>,
    /// Picture files written (six cameras and one view per pair).
    pub pictures: usize,
}

/// Why the gallery could not be made.
#[derive(Debug, thiserror::Error)]
pub enum GalleryError {
    /// `qa.jsonl` could not be read.
    #[error(transparent)]
    Records(#[from] crate::generate::stats::StatsError),
    /// A record's keyframe could not be built.
    #[error("record {id}: {source}")]
    Scene {
        /// The record's id.
        id: String,
        /// Why the keyframe could not be built.
        source: Box<crate::source::SourceError>,
    },
    /// A record's image path leaves its root, or its image cannot be read.
    #[error("record {id}: image {path:?}: {message}")]
    Image {
        /// The record's id.
        id: String,
        /// The image path as the record gives it.
        path: String,
        /// What is wrong with it.
        message: String,
    },
    /// The output folder.
    #[error(transparent)]
    Output(#[from] crate::output::FolderError),
    /// Writing a file into it.
    #[error(transparent)]
    Write(#[from] crate::output::OutputError),
}

/// The records shown for each task: `per_task` of them chosen by `seed`
/// (all when fewer), in id order.
pub fn choose(
    records: &[QaRecord],
    per_task: usize,
    seed: u64,
) -> BTreeMap<TaskId, Vec<&QaRecord>> {
    let mut by_task: BTreeMap<TaskId, Vec<&QaRecord>> = BTreeMap::new();
    for r in records {
        by_task.entry(r.task).or_default().push(r);
    }
    for (task, rs) in &mut by_task {
        rs.sort_by(|a, b| a.id.cmp(&b.id));
        let s = crate::seed::hash64(&[&seed.to_string(), task.code(), "gallery"]);
        rand::seq::SliceRandom::shuffle(rs.as_mut_slice(), &mut rand_pcg::Pcg64::seed_from_u64(s));
        rs.truncate(per_task);
        rs.sort_by(|a, b| a.id.cmp(&b.id));
    }
    by_task
}

/// Records shown per task unless asked otherwise.
pub const DEFAULT_PER_TASK: usize = 12;

/// The gallery of the run `qa` (a `qa.jsonl`; its rendered images are
/// relative to its folder, originals to `db`'s dataroot) into the folder
/// `out` (replaced as a whole, as `generate --out`; `force` as there).
pub fn gallery(
    qa: &Path,
    db: &NuScenes,
    openlane: Option<&SubsetIndex>,
    out: &Path,
    per_task: usize,
    seed: u64,
    force: bool,
) -> Result<GallerySummary, GalleryError> {
    let inputs = crate::output::RunInputs::check(out, qa, &db.dataroot)?;
    let records = crate::generate::stats::read_qa(qa)?;
    for i in records
        .iter()
        .flat_map(|r| &r.images)
        .filter(|i| i.rendered)
    {
        inputs.refuse_holding_rendered(&i.path)?;
    }
    let qa_dir = crate::files::folder_of(qa).to_path_buf();
    let chosen = choose(&records, per_task, seed);
    let pairs: Vec<(String, &QaRecord)> = chosen
        .iter()
        .flat_map(|(task, rs)| {
            rs.iter()
                .enumerate()
                .map(move |(n, r)| (picture_stem(*task, n), *r))
        })
        .collect();
    // Pictures are written into the staging folder as they are made (none
    // is held longer); a bad record drops the staging folder and leaves the
    // previous gallery as it was.
    let folder = OutputFolder::begin(out, FolderKind::Generated, force)?;
    let img_dir = folder.path().join("img");
    std::fs::create_dir(&img_dir).map_err(|source| crate::output::OutputError {
        path: img_dir.clone(),
        source,
    })?;
    let written: Vec<usize> = pairs
        .par_iter()
        .map(|(stem, r)| {
            let files = pair_pictures(r, stem, &qa_dir, db, openlane)?;
            for (name, bytes) in &files {
                write_atomic(&img_dir.join(name), bytes)?;
            }
            Ok::<_, GalleryError>(files.len())
        })
        .collect::<Result<_, _>>()?;
    let mut summary = GallerySummary {
        pictures: written.iter().sum(),
        ..GallerySummary::default()
    };
    for (task, rs) in &chosen {
        summary.per_task.insert(*task, rs.len());
        summary.pairs += rs.len();
    }
    let html = page(qa, &records, &chosen, per_task, seed);
    write_atomic(&folder.path().join("index.html"), html.as_bytes())?;
    folder.commit()?;
    Ok(summary)
}

/// The start of a shown pair's picture names: its task and its place among
/// the task's pairs (`SP-01-0003`). Names never come from a record's id,
/// which may hold anything (`/`, `..`, characters a URL must escape) and
/// need not be unique.
fn picture_stem(task: TaskId, n: usize) -> String {
    format!("{}-{n:04}", task.code())
}

/// A picture file name of a shown pair.
fn picture_name(stem: &str, what: &str, ext: &str) -> String {
    format!("{stem}_{what}.{ext}")
}

/// The six camera thumbnails and the bird's-eye view of one pair.
fn pair_pictures(
    r: &QaRecord,
    stem: &str,
    qa_dir: &Path,
    db: &NuScenes,
    openlane: Option<&SubsetIndex>,
) -> Result<Vec<(String, Vec<u8>)>, GalleryError> {
    let image_err = |path: &str, message: String| GalleryError::Image {
        id: r.id.clone(),
        path: path.to_string(),
        message,
    };
    let scene = keyframe_with_lanes(db, openlane, &r.sample_token, Default::default()).map_err(
        |source| GalleryError::Scene {
            id: r.id.clone(),
            source: Box::new(source),
        },
    )?;
    let mut out = Vec::with_capacity(r.images.len() + 1);
    for i in &r.images {
        let file = i
            .file(qa_dir, &db.dataroot)
            .map_err(|p| image_err(&i.path, p.to_string()))?;
        let camera = scene
            .camera(i.camera)
            .ok_or_else(|| image_err(&i.path, format!("the keyframe has no {}", i.camera)))?;
        let (w, h) = (camera.pinhole.width_px, camera.pinhole.height_px);
        let th = (u64::from(h) * u64::from(THUMB_W) / u64::from(w.max(1))).max(1) as u32;
        let thumb = if i.rendered {
            // Decoded at the smallest DCT scale that still covers the thumbnail.
            crate::render::read_camera_image_resized(&file, w, h, (THUMB_W, th))
                .map_err(|e| image_err(&i.path, e.message))?
        } else {
            // A --no-images run: the prompts are drawn here at full size, as
            // the loader would, then the picture is made small.
            let mut img = crate::render::read_camera_image(&file, w, h)
                .map_err(|e| image_err(&i.path, e.message))?;
            crate::render::draw_at_own_size(&mut img, &i.prompts);
            crate::render::resize(&img, (THUMB_W, th)).map_err(|m| image_err(&i.path, m))?
        };
        let jpeg = crate::render::encode_jpeg(&thumb, 80).map_err(|m| image_err(&i.path, m))?;
        out.push((picture_name(stem, i.camera.name(), "jpg"), jpeg));
    }
    let bev = crate::show::bird_eye_view(r, &scene);
    let bev = image::imageops::resize(&bev, BEV_W, BEV_W, image::imageops::FilterType::Triangle);
    let mut png = Vec::new();
    bev.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| image_err("bird's-eye view", e.to_string()))?;
    out.push((picture_name(stem, "bev", "png"), png));
    Ok(out)
}

/// `text` safe inside HTML text and attribute values.
pub fn escape(text: &str) -> String {
    let mut s = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => s.push_str("&amp;"),
            '<' => s.push_str("&lt;"),
            '>' => s.push_str("&gt;"),
            '"' => s.push_str("&quot;"),
            '\'' => s.push_str("&#39;"),
            c => s.push(c),
        }
    }
    s
}

/// A table of counts with a bar each (widths relative to the largest).
fn bar_table(html: &mut String, title: &str, rows: &[(String, usize)]) {
    let max = rows.iter().map(|r| r.1).max().unwrap_or(0).max(1);
    let _ = write!(
        html,
        "<table class=\"bars\"><caption>{}</caption>",
        escape(title)
    );
    for (name, n) in rows {
        let _ = write!(
            html,
            "<tr><th>{}</th><td class=\"n\">{n}</td><td><span class=\"bar\" style=\"width:{:.1}%\"></span></td></tr>",
            escape(name),
            100.0 * *n as f64 / max as f64
        );
    }
    html.push_str("</table>");
}

const STYLE: &str = "body{font:14px/1.4 system-ui,sans-serif;margin:16px;background:#111;color:#ddd}\
a{color:#8ab4f8}h1,h2{font-weight:600}\
#stats{display:flex;flex-wrap:wrap;gap:24px}\
table.bars{border-collapse:collapse;min-width:260px}table.bars caption{text-align:left;font-weight:600;padding:4px 0}\
table.bars th{text-align:left;font-weight:400;padding:1px 8px 1px 0}table.bars td.n{text-align:right;padding-right:8px}\
table.bars td:last-child{width:160px}.bar{display:inline-block;height:10px;background:#4a90d9}\
.pair{border-top:1px solid #333;padding:12px 0;display:flex;gap:12px;flex-wrap:wrap}\
.cams{display:grid;grid-template-columns:repeat(3,200px);gap:2px}\
.cams figure{margin:0}.cams img{width:200px;height:auto;display:block}\
.cams figcaption{font-size:11px;color:#999}.bev{width:300px;height:300px}\
.text{max-width:520px}.q{margin:0 0 6px}.a{margin:0;color:#9fd39f}.id{font-size:11px;color:#888}";

fn page(
    qa: &Path,
    records: &[QaRecord],
    chosen: &BTreeMap<TaskId, Vec<&QaRecord>>,
    per_task: usize,
    seed: u64,
) -> String {
    let stats = DatasetStats::of(records);
    let mut html = String::new();
    let _ = write!(
        html,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width\">\
         <title>saqa gallery: {}</title><style>{STYLE}</style></head><body>\n\
         <h1>SA-QA gallery</h1><p>{}: {} pairs from {} keyframes; up to {per_task} pairs a task shown \
         (seed {seed}).</p>\n<nav>",
        escape(&qa.display().to_string()),
        escape(&qa.display().to_string()),
        stats.records,
        stats.samples,
    );
    for (task, rs) in chosen {
        let _ = write!(
            html,
            "<a href=\"#{0}\">{0}</a> ({1}) ",
            task.code(),
            rs.len()
        );
    }
    html.push_str("</nav>\n<section id=\"stats\">");
    let per_task_rows: Vec<(String, usize)> = stats
        .per_task
        .iter()
        .map(|(t, n)| (t.code().to_string(), *n))
        .collect();
    bar_table(&mut html, "pairs per task", &per_task_rows);
    bar_table(
        &mut html,
        "SP-01 answers",
        &[("Yes".into(), stats.sp01_yes), ("No".into(), stats.sp01_no)],
    );
    let mut ranges: BTreeMap<&str, usize> = BTreeMap::new();
    for groups in stats.object_ranges.values() {
        for (g, n) in groups {
            *ranges.entry(g).or_default() += n;
        }
    }
    let range_rows: Vec<(String, usize)> = crate::scene::DistanceRange::ALL
        .iter()
        .map(|g| (format!("{g} m"), ranges.get(g.name()).copied().unwrap_or(0)))
        .collect();
    bar_table(&mut html, "target objects by distance", &range_rows);
    let class_rows: Vec<(String, usize)> = stats
        .per_class
        .iter()
        .map(|(c, n)| (c.clone(), *n))
        .collect();
    bar_table(&mut html, "target objects by class", &class_rows);
    html.push_str("</section>\n");
    for (task, rs) in chosen {
        let _ = writeln!(
            html,
            "<section class=\"task\" id=\"{0}\" data-task=\"{0}\"><h2>{0}: {1} of {2} pairs</h2>",
            task.code(),
            rs.len(),
            stats.per_task.get(task).copied().unwrap_or(0)
        );
        for (n, r) in rs.iter().enumerate() {
            let stem = picture_stem(*task, n);
            let _ = write!(
                html,
                "<article class=\"pair\" data-id=\"{}\"><div class=\"cams\">",
                escape(&r.id)
            );
            for cam in crate::show::LAYOUT {
                if r.images.iter().any(|i| i.camera.name() == cam) {
                    let _ = write!(
                        html,
                        "<figure><img loading=\"lazy\" src=\"img/{}\" alt=\"{cam}\"><figcaption>{cam}</figcaption></figure>",
                        picture_name(&stem, cam, "jpg")
                    );
                }
            }
            let _ = writeln!(
                html,
                "</div><img class=\"bev\" loading=\"lazy\" src=\"img/{}\" alt=\"bird's-eye view\">\
                 <div class=\"text\"><p class=\"q\">Q: {}</p><p class=\"a\">A: {}</p><p class=\"id\">{}</p></div></article>",
                picture_name(&stem, "bev", "png"),
                escape(&r.question),
                escape(&r.answer),
                escape(&r.id)
            );
        }
        html.push_str("</section>\n");
    }
    html.push_str("</body></html>\n");
    html
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escaping_covers_markup_and_quotes() {
        assert_eq!(
            escape("<CAM_FRONT, 1> & \"x\" 'y'"),
            "&lt;CAM_FRONT, 1&gt; &amp; &quot;x&quot; &#39;y&#39;"
        );
    }
}
