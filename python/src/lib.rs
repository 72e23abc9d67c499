//! `saqa._saqa`: the native half of the `saqa` Python package. Everything
//! here calls the same library code as the CLI; the pure-Python half
//! (`python/saqa/`) shapes arguments and results.
//!
//! Native work releases the GIL and runs on a rayon pool owned by the
//! current process: a pool started before a `fork` (a DataLoader's workers)
//! is never used by the child, which starts its own.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use saqa::loader::{Item, LoaderConfig, SaqaDataset};
use saqa::source::{OpenOptions, Source};
use saqa::tasks::{TaskId, Templates};

// Named by its public path, `saqa.SaqaError`, which is also where pickle
// finds it: a DataLoader worker sends its errors to the main process pickled.
create_exception!(
    saqa,
    SaqaError,
    PyValueError,
    "A saqa error: the same message the CLI prints (file, line, token)."
);

/// The CLI's message of an error (file, line, token).
fn message(err: &(dyn std::error::Error + 'static)) -> String {
    saqa::error_message(err)
}

fn py_err(err: impl std::error::Error + 'static) -> PyErr {
    SaqaError::new_err(message(&err))
}

/// This process's rayon pool (a forked child builds its own).
fn pool() -> PyResult<Arc<rayon::ThreadPool>> {
    static POOL: Mutex<Option<(u32, Arc<rayon::ThreadPool>)>> = Mutex::new(None);
    let pid = std::process::id();
    let mut guard = POOL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some((owner, pool)) = guard.as_ref()
        && *owner == pid
    {
        return Ok(Arc::clone(pool));
    }
    let threads = std::env::var("SAQA_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let pool = Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| SaqaError::new_err(format!("starting worker threads: {e}")))?,
    );
    // A parent's pool has no threads in a forked child: never drop it there.
    if let Some(old) = guard.replace((pid, Arc::clone(&pool))) {
        std::mem::forget(old);
    }
    Ok(pool)
}

/// Run `f` without the GIL on this process's pool.
fn native<T: Send>(py: Python<'_>, f: impl FnOnce() -> T + Send) -> PyResult<T> {
    let pool = pool()?;
    Ok(py.detach(|| pool.install(f)))
}

/// serde_json -> Python objects.
fn to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value;
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        Value::Number(n) => {
            if let Some(i) = n.as_i64() {
                i.into_pyobject(py)?.into_any()
            } else if let Some(u) = n.as_u64() {
                u.into_pyobject(py)?.into_any()
            } else {
                n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any()
            }
        }
        Value::String(s) => s.into_pyobject(py)?.into_any(),
        Value::Array(a) => {
            let list = PyList::empty(py);
            for x in a {
                list.append(to_py(py, x)?)?;
            }
            list.into_any()
        }
        Value::Object(m) => {
            let d = PyDict::new(py);
            for (k, x) in m {
                d.set_item(k, to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

fn json_to_py<'py>(py: Python<'py>, v: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let value = serde_json::to_value(v).map_err(py_err)?;
    to_py(py, &value)
}

/// A setting given by name, or (`None`) the library's default: defaults live
/// in the Rust configs alone.
fn parsed_or_default<T>(name: Option<&str>) -> PyResult<T>
where
    T: std::str::FromStr<Err = String> + Default,
{
    name.map_or_else(
        || Ok(T::default()),
        |n| n.parse().map_err(SaqaError::new_err),
    )
}

fn tasks_of(tasks: Option<Vec<String>>) -> PyResult<Vec<TaskId>> {
    match tasks {
        None => Ok(TaskId::ALL.to_vec()),
        Some(list) => saqa::tasks::parse_task_list(&list).map_err(SaqaError::new_err),
    }
}

/// An opened dataset: nuScenes tables, OpenLane-V2 lanes and splits.
#[pyclass(frozen, name = "Source", module = "saqa._saqa")]
struct NuScenes {
    source: Source,
}

#[pymethods]
impl NuScenes {
    #[new]
    #[pyo3(signature = (*, dataroot=None, version=None, openlane=None, splits=None))]
    fn new(
        py: Python<'_>,
        dataroot: Option<PathBuf>,
        version: Option<String>,
        openlane: Option<PathBuf>,
        splits: Option<PathBuf>,
    ) -> PyResult<Self> {
        let options = OpenOptions {
            dataroot,
            version,
            openlane,
            splits,
        };
        let source = native(py, || Source::open(&options))?.map_err(py_err)?;
        Ok(NuScenes { source })
    }

    /// The dataroot.
    #[getter]
    fn dataroot(&self) -> PathBuf {
        self.source.dataroot.clone()
    }

    /// The table folder.
    #[getter]
    fn version(&self) -> String {
        self.source.version.clone()
    }

    /// Whether OpenLane-V2 lanes are attached.
    #[getter]
    fn has_lanes(&self) -> bool {
        self.source.openlane.is_some()
    }

    /// The scene names of a split.
    fn scenes(&self, split: &str) -> PyResult<Vec<String>> {
        self.source.split_scenes(split).map_err(py_err)
    }

    /// The split names of the split source.
    fn splits(&self) -> Vec<String> {
        self.source
            .splits
            .as_ref()
            .map(|s| s.names().into_iter().map(str::to_string).collect())
            .unwrap_or_default()
    }

    /// Every sample token, by scene name then time.
    fn sample_tokens(&self) -> Vec<String> {
        self.source.db.sample_tokens_sorted()
    }

    /// The sample tokens of a split, by scene name then time.
    fn split_samples(&self, split: &str) -> PyResult<Vec<String>> {
        Ok(self.source.split_samples(split).map_err(py_err)?.samples)
    }

    /// The `saqa inspect` JSON of a sample (lanes included when attached).
    fn inspect<'py>(&self, py: Python<'py>, sample_token: &str) -> PyResult<Bound<'py, PyAny>> {
        let source = &self.source;
        let value = native(py, || -> Result<serde_json::Value, String> {
            saqa::source::inspect(&source.db, source.openlane.as_deref(), sample_token)
                .map(|i| i.json)
                .map_err(|e| message(&e))
        })?
        .map_err(SaqaError::new_err)?;
        to_py(py, &value)
    }

    /// What loading found: record counts, dangling links, the cache.
    fn report<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let db = &self.source.db;
        let dangling: serde_json::Map<String, serde_json::Value> = db
            .report
            .dangling_links
            .iter()
            .map(|((t, f), n)| (format!("{t}.{f}"), (*n).into()))
            .collect();
        let cache = match &db.report.cache {
            saqa::nuscenes::CacheStatus::NotUsed => serde_json::json!({"status": "not used"}),
            saqa::nuscenes::CacheStatus::Hit(p) => {
                serde_json::json!({"status": "hit", "path": p})
            }
            saqa::nuscenes::CacheStatus::Written { path, reason } => {
                serde_json::json!({"status": "written", "path": path, "reason": reason})
            }
            other => serde_json::json!({"status": format!("{other:?}")}),
        };
        let v = serde_json::json!({
            "dataroot": self.source.dataroot,
            "version": self.source.version,
            "records": {
                "scene": db.scene.len(),
                "sample": db.sample.len(),
                "instance": db.instance.len(),
                "sample_annotation": db.sample_annotation.len(),
                "sample_data": db.sample_data.len(),
                "ego_pose": db.ego_pose.len(),
            },
            "dangling_links": dangling,
            "cache": cache,
            "lanes": self.source.openlane.is_some(),
        });
        to_py(py, &v)
    }
}

/// The on-the-fly loader over a split: item = f(seed, epoch, index).
#[pyclass(frozen, module = "saqa._saqa")]
struct Dataset {
    inner: Arc<SaqaDataset>,
}

#[pymethods]
impl Dataset {
    #[new]
    #[pyo3(signature = (db, *, split=None, seed=None, tasks=None, per_sample=None, image_size=None, rank=None, world_size=None, load_points=true, blind=false, sp01_yes=None, per_task=None, balance_targets=None, sp01_drivable=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        db: &NuScenes,
        split: Option<&str>,
        seed: Option<u64>,
        tasks: Option<Vec<String>>,
        per_sample: Option<usize>,
        image_size: Option<(u32, u32)>,
        rank: Option<usize>,
        world_size: Option<usize>,
        load_points: bool,
        blind: bool,
        sp01_yes: Option<f64>,
        per_task: Option<BTreeMap<String, usize>>,
        balance_targets: Option<&str>,
        sp01_drivable: Option<&str>,
    ) -> PyResult<Self> {
        let scenes = db
            .source
            .split_scenes(split.unwrap_or(saqa::source::DEFAULT_SPLIT))
            .map_err(py_err)?;
        let defaults = LoaderConfig::default();
        let config = LoaderConfig {
            seed: seed.unwrap_or(defaults.seed),
            tasks: tasks_of(tasks)?,
            // Checked with every other setting by the loader itself.
            partition: saqa::loader::Partition {
                rank: rank.unwrap_or(defaults.partition.rank),
                world_size: world_size.unwrap_or(defaults.partition.world_size),
            },
            load_points,
            per_sample: per_sample.unwrap_or(defaults.per_sample),
            per_task: per_task_of(per_task)?,
            image_size,
            blind,
            task_config: saqa::tasks::TaskConfig {
                sp01_yes,
                balance: parsed_or_default(balance_targets)?,
                sp01_drivable: parsed_or_default(sp01_drivable)?,
                ..Default::default()
            },
            ..defaults
        };
        let templates = Templates::bundled().map_err(py_err)?;
        let inner = SaqaDataset::new(
            Arc::clone(&db.source.db),
            db.source.openlane.clone(),
            Arc::new(templates),
            &scenes,
            config,
        )
        .map_err(py_err)?;
        Ok(Dataset {
            inner: Arc::new(inner),
        })
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// Slots of one epoch over all ranks.
    fn total_slots(&self) -> usize {
        self.inner.total_slots()
    }

    /// Draws asked for that no slot holds: their sample has fewer distinct choices.
    fn capped_draws(&self) -> usize {
        self.inner.capped_draws()
    }

    /// Samples of the split.
    fn num_samples(&self) -> usize {
        self.inner.samples().len()
    }

    /// Item `index` of `epoch` (a slot that cannot be made is served by the
    /// next makeable slot of this rank).
    fn get<'py>(&self, py: Python<'py>, epoch: u64, index: usize) -> PyResult<Bound<'py, PyAny>> {
        let ds = &self.inner;
        let item = native(py, || ds.item(epoch, index))?.map_err(py_err)?;
        item_dict(py, item)
    }

    /// Items of `epoch` at `indices`, made in parallel in one native call.
    /// `alloc(shape)`, when given, returns the writable C-contiguous uint8
    /// array of that shape, (B, cameras, H, W, 3), to decode the batch into
    /// (e.g. a view of a shared-memory tensor in a DataLoader worker).
    #[pyo3(signature = (epoch, indices, alloc=None))]
    fn get_many<'py>(
        &self,
        py: Python<'py>,
        epoch: u64,
        indices: Vec<usize>,
        alloc: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyList>> {
        use rayon::prelude::*;
        let ds = &self.inner;
        // First every item is chosen and its prompts laid out (cheap), so the
        // batch's image sizes are known before any pixel is decoded.
        let prepared = native(py, || {
            indices
                .par_iter()
                .map(|&i| ds.prepare(epoch, i))
                .collect::<Result<Vec<_>, _>>()
        })?
        .map_err(py_err)?;
        // When every image of the batch has one size, the JPEGs are decoded
        // straight into a single (B, cameras, H, W, 3) array and each item's
        // images are views of it, so `saqa.torch.collate` stacks them
        // without a copy. Otherwise each image is its own array.
        let shape = prepared.first().and_then(|p| {
            let sizes = p.image_sizes();
            let &(w, h) = sizes.first()?;
            prepared
                .iter()
                .all(|q| {
                    let s = q.image_sizes();
                    s.len() == sizes.len() && s.iter().all(|&d| d == (w, h))
                })
                .then_some((sizes.len(), h as usize, w as usize))
        });
        let list = PyList::empty(py);
        match shape {
            Some((n, h, w)) => {
                let per_item = n * h * w * 3;
                let b = prepared.len();
                let (array, items) = match alloc {
                    Some(alloc) => {
                        let array = alloc.call1(((b, n, h, w, 3),))?;
                        let target = array.cast::<numpy::PyArrayDyn<u8>>().map_err(|_| {
                            SaqaError::new_err("alloc must return a numpy uint8 array")
                        })?;
                        if target.shape() != [b, n, h, w, 3] {
                            return Err(SaqaError::new_err(format!(
                                "alloc returned shape {:?}, expected {:?}",
                                target.shape(),
                                [b, n, h, w, 3]
                            )));
                        }
                        let mut rw = target.try_readwrite().map_err(|e| {
                            SaqaError::new_err(format!("alloc's array is not writable: {e}"))
                        })?;
                        let out = rw.as_slice_mut().map_err(|_| {
                            SaqaError::new_err("alloc's array must be C-contiguous")
                        })?;
                        let items = native(py, move || render_batch(out, per_item, prepared))?;
                        drop(rw);
                        (array, items)
                    }
                    None => {
                        let len = prepared.len() * per_item;
                        let (buffer, items) = native(py, move || {
                            // Every byte is written by the decoders, so a recycled
                            // buffer needs no clearing.
                            let mut buffer = batch_buffer(len)?;
                            let items = render_batch(&mut buffer, per_item, prepared);
                            Some((buffer, items))
                        })?
                        .ok_or_else(|| {
                            pyo3::exceptions::PyMemoryError::new_err(format!(
                                "a batch of {b} items x {n} images of {w} x {h} pixels \
                                 ({len} bytes) could not be allocated: use a smaller image_size \
                                 or fewer items at once"
                            ))
                        })?;
                        let array = batch_array(py, buffer)?
                            .reshape([b, n, h, w, 3])?
                            .into_any();
                        (array, items)
                    }
                };
                let items = items.map_err(py_err)?;
                for (i, item) in items.into_iter().enumerate() {
                    let d = item_dict(py, item)?;
                    let views = PyList::empty(py);
                    for c in 0..n {
                        views.append(array.get_item((i, c))?)?;
                    }
                    d.set_item("images", views)?;
                    list.append(d)?;
                }
            }
            None => {
                let items = native(py, move || {
                    prepared
                        .into_par_iter()
                        .map(|p| p.render())
                        .collect::<Result<Vec<_>, _>>()
                })?
                .map_err(py_err)?;
                for item in items {
                    list.append(item_dict(py, item)?)?;
                }
            }
        }
        Ok(list)
    }

    /// Why slot `index` of `epoch` cannot be made, or None when it can.
    fn skip_reason(&self, py: Python<'_>, epoch: u64, index: usize) -> PyResult<Option<String>> {
        let ds = &self.inner;
        let slot = native(py, || ds.get(epoch, index))?.map_err(py_err)?;
        Ok(match slot {
            saqa::loader::Slot::Item(_) => None,
            saqa::loader::Slot::Skipped(s) => Some(s.reason().to_string()),
        })
    }
}

/// Decode the `prepared` items into consecutive `per_item`-byte chunks of
/// `out`, in parallel.
fn render_batch(
    out: &mut [u8],
    per_item: usize,
    prepared: Vec<saqa::loader::Prepared>,
) -> Result<Vec<Item>, saqa::loader::LoaderError> {
    use rayon::prelude::*;
    out.par_chunks_mut(per_item.max(1))
        .zip(prepared)
        .map(|(out, p)| p.render_into(out))
        .collect()
}

/// Batch image buffers whose arrays Python has freed, kept for the next
/// batches: a fresh buffer of a few hundred MB is mapped page by page by the
/// kernel, which costs about a third of the decoding time; a recycled one is
/// already mapped. At most [`IDLE_BUFFERS`] wait here (the batch a training
/// loop holds while the next one is made, and one more).
static IDLE: Mutex<Vec<Vec<u8>>> = Mutex::new(Vec::new());
const IDLE_BUFFERS: usize = 2;

/// A buffer of `len` bytes, recycled when one of that size is idle (its
/// contents are then the old batch's, to be overwritten); `None` when the
/// memory cannot be had (an error for Python, never an abort).
fn batch_buffer(len: usize) -> Option<Vec<u8>> {
    let mut idle = IDLE
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    match idle.iter().position(|b| b.len() == len) {
        Some(i) => Some(idle.swap_remove(i)),
        None => {
            drop(idle);
            let mut buffer = Vec::new();
            buffer.try_reserve_exact(len).ok()?;
            buffer.resize(len, 0);
            Some(buffer)
        }
    }
}

/// The owner of a batch's pixels: the numpy array's base object. When Python
/// frees the array (and every view and tensor of it), the buffer goes back
/// to [`IDLE`].
#[pyclass(frozen)]
struct BatchBuffer {
    data: Vec<u8>,
}

impl Drop for BatchBuffer {
    fn drop(&mut self) {
        let data = std::mem::take(&mut self.data);
        let mut idle = IDLE
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if idle.len() >= IDLE_BUFFERS {
            idle.remove(0);
        }
        idle.push(data);
    }
}

/// A 1-D uint8 array over `buffer`, owned by a [`BatchBuffer`].
fn batch_array<'py>(py: Python<'py>, buffer: Vec<u8>) -> PyResult<Bound<'py, PyArray1<u8>>> {
    let owner = Bound::new(py, BatchBuffer { data: buffer })?;
    let data = &owner.get().data;
    // SAFETY: the view's memory is the BatchBuffer's Vec, which is never
    // touched again until the BatchBuffer is dropped, and the array holds a
    // reference to the BatchBuffer (its base) for as long as it lives.
    let view = unsafe { numpy::ndarray::ArrayView1::from_shape_ptr(data.len(), data.as_ptr()) };
    Ok(unsafe { PyArray1::borrow_from_array(&view, owner.clone().into_any()) })
}

/// An item as a dict of Python values and numpy arrays (image and point
/// buffers are handed over, not copied).
fn item_dict<'py>(py: Python<'py>, item: Item) -> PyResult<Bound<'py, PyAny>> {
    let d = PyDict::new(py);
    d.set_item("id", &item.id)?;
    d.set_item("task", item.task.code())?;
    d.set_item("sample_token", &item.sample_token)?;
    d.set_item("epoch", item.epoch)?;
    d.set_item("index", item.index)?;
    d.set_item("question", &item.question)?;
    d.set_item("answer", &item.answer)?;
    d.set_item("target", json_to_py(py, &item.target)?)?;
    let n = item.images.len();
    let mut intrinsics = Vec::with_capacity(n * 9);
    let mut extrinsics = Vec::with_capacity(n * 16);
    let images = PyList::empty(py);
    let cameras = PyList::empty(py);
    let prompts = PyList::empty(py);
    for cam in item.images {
        let k = cam.intrinsic;
        for r in 0..3 {
            for c in 0..3 {
                intrinsics.push(k[(r, c)]);
            }
        }
        let m = cam.camera_from_ego.to_homogeneous();
        for r in 0..4 {
            for c in 0..4 {
                extrinsics.push(m[(r, c)]);
            }
        }
        cameras.append(cam.channel.name())?;
        prompts.append(json_to_py(py, &cam.prompts)?)?;
        let (w, h) = (cam.rgb.width() as usize, cam.rgb.height() as usize);
        if w > 0 && h > 0 {
            let array = PyArray1::from_vec(py, cam.rgb.into_raw()).reshape([h, w, 3])?;
            images.append(array)?;
        }
    }
    d.set_item("images", images)?;
    d.set_item("cameras", cameras)?;
    d.set_item("prompts", prompts)?;
    d.set_item(
        "intrinsics",
        PyArray1::from_vec(py, intrinsics).reshape([n, 3, 3])?,
    )?;
    d.set_item(
        "camera_from_ego",
        PyArray1::from_vec(py, extrinsics).reshape([n, 4, 4])?,
    )?;
    match item.points {
        Some(points) => {
            let count = points.len();
            let mut flat = Vec::with_capacity(count * 4);
            for p in &points {
                flat.extend_from_slice(&[
                    p.xyz_in_ego[0],
                    p.xyz_in_ego[1],
                    p.xyz_in_ego[2],
                    p.intensity,
                ]);
            }
            d.set_item("points", PyArray1::from_vec(py, flat).reshape([count, 4])?)?;
        }
        None => d.set_item("points", py.None())?,
    }
    d.set_item("objects", json_to_py(py, &item.objects)?)?;
    Ok(d.into_any())
}

/// Where evaluation input comes from: a JSONL path, or records in memory as
/// JSON texts (the Python half serialises dicts), each one a text or, where
/// Python could not serialise it, `(why,)`.
#[derive(FromPyObject)]
enum Input {
    Path(PathBuf),
    Records(Vec<Record>),
}

/// One record given in memory.
#[derive(FromPyObject)]
enum Record {
    Text(String),
    Unserialisable((String,)),
}

impl Input {
    /// The file, when the input is one.
    fn path(&self) -> Option<PathBuf> {
        match self {
            Input::Path(p) => Some(p.clone()),
            Input::Records(_) => None,
        }
    }

    fn read(self, name: &str) -> Result<saqa::eval::input::JsonLines, String> {
        match self {
            Input::Path(p) => saqa::eval::input::read_jsonl(&p).map_err(|e| message(&e)),
            Input::Records(records) => {
                let values = records
                    .into_iter()
                    .map(|r| match r {
                        Record::Text(t) => serde_json::from_str(&t)
                            .map_err(|e| format!("not JSON-serialisable ({e})")),
                        Record::Unserialisable((why,)) => Err(why),
                    })
                    .collect();
                saqa::eval::input::JsonLines::from_parsed(name, values).map_err(|e| message(&e))
            }
        }
    }
}

fn report<'py>(
    py: Python<'py>,
    r: Result<impl serde::Serialize, String>,
) -> PyResult<Bound<'py, PyAny>> {
    json_to_py(py, &r.map_err(SaqaError::new_err)?)
}

/// `saqa eval grounding`.
#[pyfunction]
#[pyo3(signature = (predictions, *, bench=None))]
fn eval_grounding<'py>(
    py: Python<'py>,
    predictions: Input,
    bench: Option<Input>,
) -> PyResult<Bound<'py, PyAny>> {
    let r = native(py, || {
        let bench_path = bench.as_ref().and_then(Input::path);
        let p = predictions.read("predictions")?;
        let b = bench.map(|b| b.read("bench")).transpose()?;
        let benchmark = checked_benchmark(bench_path.as_deref(), "grounding", &p)?;
        let mut r = saqa::eval::grounding::evaluate_lines(&p, b.as_ref());
        r.benchmark = benchmark;
        Ok(r)
    })?;
    report(py, r)
}

/// The manifest check of a benchmark given as a file, as `saqa eval` makes it.
fn checked_benchmark(
    bench: Option<&std::path::Path>,
    kind: &str,
    predictions: &saqa::eval::input::JsonLines,
) -> Result<Option<saqa::bench::manifest::BenchmarkId>, String> {
    match bench {
        Some(path) => {
            saqa::bench::manifest::check(path, kind, &predictions.file, &predictions.records)
                .map_err(|e| message(&e))
        }
        None => Ok(None),
    }
}

/// `saqa eval planning`.
#[pyfunction]
#[pyo3(signature = (predictions, gt, *, protocol=None))]
fn eval_planning<'py>(
    py: Python<'py>,
    predictions: Input,
    gt: Input,
    protocol: Option<&str>,
) -> PyResult<Bound<'py, PyAny>> {
    let want: saqa::eval::planning::Protocol = parsed_or_default(protocol)?;
    let r = native(py, || {
        let gt_path = gt.path();
        let p = predictions.read("predictions")?;
        let g = gt.read("gt")?;
        let benchmark = checked_benchmark(gt_path.as_deref(), "planning", &p)?;
        let mut r = saqa::eval::planning::evaluate_lines(&p, &g);
        r.benchmark = benchmark;
        saqa::eval::planning::check_protocol(&r, &g.file, want)?;
        Ok(r)
    })?;
    report(py, r)
}

/// `saqa eval language`.
#[pyfunction]
#[pyo3(signature = (predictions, *, pretokenized=false))]
fn eval_language<'py>(
    py: Python<'py>,
    predictions: Input,
    pretokenized: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let r = native(py, || {
        let p = predictions.read("predictions")?;
        Ok(saqa::eval::language::evaluate_lines(&p, pretokenized))
    })?;
    report(py, r)
}

/// `saqa eval qa`.
#[pyfunction]
#[pyo3(signature = (predictions, *, qa=None))]
fn eval_qa<'py>(
    py: Python<'py>,
    predictions: Input,
    qa: Option<Input>,
) -> PyResult<Bound<'py, PyAny>> {
    let r = native(py, || {
        let qa_path = qa.as_ref().and_then(Input::path);
        let p = predictions.read("predictions")?;
        let q = qa.map(|q| q.read("qa")).transpose()?;
        let benchmark = match &qa_path {
            Some(path) => saqa::eval::qa::check_benchmark(path, &p.file, &p.records)
                .map_err(|e| message(&e))?,
            None => None,
        };
        let mut r = saqa::eval::qa::evaluate_lines(&p, q.as_ref());
        r.benchmark = benchmark;
        Ok(r)
    })?;
    report(py, r)
}

/// Per-task draw counts from `{"SP-02": 3, ...}` (checked with the settings).
fn per_task_of(
    per_task: Option<BTreeMap<String, usize>>,
) -> PyResult<BTreeMap<saqa::tasks::TaskId, usize>> {
    per_task
        .unwrap_or_default()
        .into_iter()
        .map(|(code, n)| {
            let t = saqa::tasks::parse_task_list(&[code.as_str()]).map_err(SaqaError::new_err)?;
            Ok((t[0], n))
        })
        .collect()
}

/// `saqa bench grounding` records of a split, in memory.
#[pyfunction]
#[pyo3(signature = (db, *, split=None, seed=None))]
fn bench_grounding<'py>(
    py: Python<'py>,
    db: &NuScenes,
    split: Option<&str>,
    seed: Option<u64>,
) -> PyResult<Bound<'py, PyAny>> {
    let split = split.unwrap_or(saqa::bench::DEFAULT_SPLIT);
    let seed = seed.unwrap_or(saqa::seed::DEFAULT_SEED);
    let samples = db.source.split_samples(split).map_err(py_err)?.samples;
    let source = &db.source;
    let r = native(py, || {
        let templates = Templates::bundled().map_err(|e| message(&e))?;
        saqa::bench::grounding::benchmark(
            &source.db,
            &samples,
            seed,
            &templates,
            &saqa::tasks::TaskConfig::default(),
        )
        .map_err(|e| message(&e))
    })?;
    report(py, r)
}

/// `saqa bench baseline`: blind answers to the records of a qa.jsonl (`qa`)
/// or a grounding benchmark (`grounding`), from `split`'s statistics.
#[pyfunction]
#[pyo3(signature = (db, *, split=None, qa=None, grounding=None, seed=None, lidar=false))]
fn bench_baseline<'py>(
    py: Python<'py>,
    db: &NuScenes,
    split: Option<&str>,
    qa: Option<Input>,
    grounding: Option<Input>,
    seed: Option<u64>,
    lidar: bool,
) -> PyResult<Bound<'py, PyAny>> {
    use saqa::eval::baseline::{Baseline, Readout, RecordKind};
    let split = split.unwrap_or(saqa::source::DEFAULT_SPLIT);
    let seed = seed.unwrap_or(saqa::seed::DEFAULT_SEED);
    if lidar && qa.is_some() {
        return Err(SaqaError::new_err(
            "lidar: the LiDAR readout answers the grounding benchmark's records (grounding=...)",
        ));
    }
    let readout = if lidar {
        Readout::Lidar
    } else {
        Readout::Blind
    };
    let (input, kind, name) = match (qa, grounding) {
        (Some(q), None) => (q, RecordKind::Qa, "qa"),
        (None, Some(g)) => (g, RecordKind::Grounding, "grounding"),
        _ => {
            return Err(SaqaError::new_err(
                "give the records to answer: qa=... or grounding=... (one of them)",
            ));
        }
    };
    let samples = db.source.split_samples(split).map_err(py_err)?.samples;
    let source = &db.source;
    let r = native(py, || {
        let templates = Templates::bundled().map_err(|e| message(&e))?;
        let stats = Baseline::of_split(
            &source.db,
            source.openlane.as_deref(),
            &samples,
            &templates,
            &saqa::tasks::TaskConfig::default(),
            seed,
        )
        .map_err(|e| message(&e))?;
        let input_path = input.path();
        let lines = input.read(name)?;
        let benchmark = input_path
            .map(|p| saqa::eval::baseline::benchmark_of(&p, kind))
            .transpose()
            .map_err(|e| message(&e))?
            .flatten();
        let answers = stats.answer_records_with(&source.db, &lines, kind, &templates, readout);
        if let Some(why) = saqa::eval::baseline::no_records(&lines, kind, &answers) {
            return Err(why);
        }
        if let Some(why) = saqa::eval::baseline::unread_sweeps(&answers) {
            return Err(why);
        }
        let warnings = saqa::eval::baseline::warnings(&lines, split, &samples);
        let predictions: Vec<serde_json::Value> = answers
            .answers
            .iter()
            .map(|(id, p)| saqa::eval::baseline::prediction_record(id, p, benchmark.as_ref()))
            .collect();
        Ok(serde_json::json!({
            "predictions": predictions,
            "problems": answers.problems,
            "warnings": warnings,
            "lidar_fallbacks": answers.lidar_fallbacks,
        }))
    })?;
    report(py, r)
}

/// `saqa bench planning` records of a split, in memory.
#[pyfunction]
#[pyo3(signature = (db, *, split=None, protocol=None, map=false, map_dir=None))]
fn bench_planning<'py>(
    py: Python<'py>,
    db: &NuScenes,
    split: Option<&str>,
    protocol: Option<&str>,
    map: bool,
    map_dir: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let protocol: saqa::bench::planning::Protocol = parsed_or_default(protocol)?;
    let samples = db
        .source
        .split_samples(split.unwrap_or(saqa::bench::DEFAULT_SPLIT))
        .map_err(py_err)?
        .samples;
    let source = &db.source;
    let map_dir = saqa::bench::planning::map_folder(&source.dataroot, map, map_dir);
    let r = native(py, || {
        saqa::bench::planning::benchmark(&source.db, &samples, protocol, map_dir.as_deref())
            .map(|b| b.records)
            .map_err(|e| message(&e))
    })?;
    report(py, r)
}

/// `saqa generate`: the same files as the CLI; returns the summary.
#[pyfunction]
#[pyo3(signature = (out, db, *, split=None, tasks=None, seed=None, epoch=None, shard=None, format=None, images=true, per_sample=None, force=false, image_root=None, allow_unresolved=false, blind=false, sp01_yes=None, per_task=None, balance_targets=None, sp01_drivable=None, shard_size=None))]
#[allow(clippy::too_many_arguments)]
fn generate<'py>(
    py: Python<'py>,
    out: PathBuf,
    db: &NuScenes,
    split: Option<&str>,
    tasks: Option<Vec<String>>,
    seed: Option<u64>,
    epoch: Option<u64>,
    shard: Option<(usize, usize)>,
    format: Option<&str>,
    images: bool,
    per_sample: Option<usize>,
    force: bool,
    image_root: Option<String>,
    allow_unresolved: bool,
    blind: bool,
    sp01_yes: Option<f64>,
    per_task: Option<BTreeMap<String, usize>>,
    balance_targets: Option<&str>,
    sp01_drivable: Option<&str>,
    shard_size: Option<ShardSize>,
) -> PyResult<Bound<'py, PyAny>> {
    let mut config = saqa::generate::GenerateConfig::new(Vec::new(), out);
    if let Some(format) = format {
        config.format = parse_format(format)?;
    }
    config.shard_bytes = saqa::generate::shards::shard_size_for(
        config.format,
        shard_size.map(ShardSize::bytes).transpose()?,
    )
    .map_err(SaqaError::new_err)?;
    config.image_root = parse_image_root(image_root)?;
    if let Some((k, n)) = shard {
        config.shard = saqa::source::Shard::new(k, n).map_err(SaqaError::new_err)?;
    }
    config.tasks = tasks_of(tasks)?;
    config.per_sample = per_sample.unwrap_or(config.per_sample);
    config.seed = seed.unwrap_or(config.seed);
    config.epoch = epoch.unwrap_or(config.epoch);
    config.images = images;
    config.force = force;
    config.allow_unresolved = allow_unresolved;
    config.blind = blind;
    config.task_config.sp01_yes = sp01_yes;
    config.per_task = per_task_of(per_task)?;
    config.task_config.balance = parsed_or_default(balance_targets)?;
    config.task_config.sp01_drivable = parsed_or_default(sp01_drivable)?;
    config.check().map_err(SaqaError::new_err)?;
    config.split_scenes = db
        .source
        .split_scenes(split.unwrap_or(saqa::source::DEFAULT_SPLIT))
        .map_err(py_err)?;
    let source = &db.source;
    let r = native(py, || {
        let templates = Templates::bundled().map_err(|e| message(&e))?;
        saqa::generate::generate(
            &source.db,
            source.openlane.as_deref(),
            &templates,
            &config,
            &|_, _| {},
        )
        .map_err(|e| message(&e))
    })?;
    report(py, r)
}

/// A shard size: a byte count, or a string such as "1G" or "64MiB".
#[derive(FromPyObject)]
enum ShardSize {
    Bytes(u64),
    Text(String),
}

impl ShardSize {
    fn bytes(self) -> PyResult<u64> {
        match self {
            ShardSize::Bytes(n) => Ok(n),
            ShardSize::Text(s) => {
                saqa::generate::shards::parse_size(&s).map_err(SaqaError::new_err)
            }
        }
    }
}

fn parse_format(format: &str) -> PyResult<saqa::generate::Format> {
    format.parse().map_err(SaqaError::new_err)
}

fn parse_image_root(
    image_root: Option<String>,
) -> PyResult<Option<saqa::generate::trainer::ImageRoot>> {
    image_root
        .map(|r| r.parse().map_err(SaqaError::new_err))
        .transpose()
}

/// `saqa export`: a run's qa.jsonl in a trainer's layout; returns what was written.
#[pyfunction]
#[pyo3(signature = (qa, format, out, *, dataroot=None, image_root=None, force=false, allow_unresolved=false, shard_size=None, version=None))]
#[allow(clippy::too_many_arguments)]
fn export<'py>(
    py: Python<'py>,
    qa: PathBuf,
    format: &str,
    out: PathBuf,
    dataroot: Option<PathBuf>,
    image_root: Option<String>,
    force: bool,
    allow_unresolved: bool,
    shard_size: Option<ShardSize>,
    version: Option<String>,
) -> PyResult<Bound<'py, PyAny>> {
    let format = parse_format(format)?;
    let size = saqa::generate::shards::check_export_options(
        format,
        image_root.is_some(),
        shard_size.map(ShardSize::bytes).transpose()?,
    )
    .map_err(SaqaError::new_err)?;
    let image_root = parse_image_root(image_root)?;
    let dataroot = dataroot.unwrap_or_else(saqa::source::bundled_dataroot);
    let r = native(py, || {
        if format.is_shards() {
            return saqa::generate::shards::export_shards(
                &qa,
                &dataroot,
                version.as_deref(),
                format,
                &out,
                force,
                size,
            )
            .map_err(|e| message(&e));
        }
        saqa::generate::trainer::export(
            &qa,
            &dataroot,
            format,
            &out,
            image_root.as_ref(),
            force,
            allow_unresolved,
        )
        .map_err(|e| message(&e))
    })?;
    report(py, r)
}

/// `saqa combine`: the outputs of a run's scene shards as the run's output; returns what was written.
#[pyfunction]
#[pyo3(signature = (parts, out, *, force=false))]
fn combine<'py>(
    py: Python<'py>,
    parts: Vec<PathBuf>,
    out: PathBuf,
    force: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let r = native(py, || {
        saqa::generate::combine::combine(&parts, &out, force).map_err(|e| message(&e))
    })?;
    report(py, r)
}

/// A record's id as the tar-safe key of its WebDataset sample.
#[pyfunction]
fn sample_key(id: &str) -> String {
    saqa::generate::shards::sample_key(id)
}

/// The record id of a WebDataset sample's key; None for a key no id gives.
#[pyfunction]
fn sample_id(key: &str) -> Option<String> {
    saqa::generate::shards::sample_id(key)
}

/// `saqa gallery`: a static HTML page of a run; returns what it holds.
#[pyfunction]
#[pyo3(signature = (qa, out, db, *, per_task=None, seed=None, force=false))]
fn gallery<'py>(
    py: Python<'py>,
    qa: PathBuf,
    out: PathBuf,
    db: &NuScenes,
    per_task: Option<usize>,
    seed: Option<u64>,
    force: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let per_task = per_task.unwrap_or(saqa::gallery::DEFAULT_PER_TASK);
    let seed = seed.unwrap_or(saqa::seed::DEFAULT_SEED);
    let source = &db.source;
    let r = native(py, || {
        saqa::gallery::gallery(
            &qa,
            &source.db,
            source.openlane.as_deref(),
            &out,
            per_task,
            seed,
            force,
        )
        .map_err(|e| message(&e))
    })?;
    report(py, r)
}

#[pymodule]
fn _saqa(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("SaqaError", m.py().get_type::<SaqaError>())?;
    m.add_class::<NuScenes>()?;
    m.add_class::<Dataset>()?;
    m.add_function(wrap_pyfunction!(eval_grounding, m)?)?;
    m.add_function(wrap_pyfunction!(eval_planning, m)?)?;
    m.add_function(wrap_pyfunction!(eval_language, m)?)?;
    m.add_function(wrap_pyfunction!(eval_qa, m)?)?;
    m.add_function(wrap_pyfunction!(bench_grounding, m)?)?;
    m.add_function(wrap_pyfunction!(bench_baseline, m)?)?;
    m.add_function(wrap_pyfunction!(bench_planning, m)?)?;
    m.add_function(wrap_pyfunction!(generate, m)?)?;
    m.add_function(wrap_pyfunction!(export, m)?)?;
    m.add_function(wrap_pyfunction!(combine, m)?)?;
    m.add_function(wrap_pyfunction!(sample_key, m)?)?;
    m.add_function(wrap_pyfunction!(sample_id, m)?)?;
    m.add_function(wrap_pyfunction!(gallery, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
