//! `waymark._waymark`: the native half of the `waymark` Python package. It wraps the envs,
//! datasets and registry crates only (no learning core, no recorder), so it builds in minutes;
//! the Gymnasium classes around it are Python (`python/waymark/`), because a PyO3 class cannot
//! subclass `gymnasium.Env`.
//!
//! Every Rust error becomes a Python exception carrying the Rust message: unknown ids raise
//! `KeyError`, bad values (actions, maze files, options, dataset files) `ValueError`, stepping
//! a finished episode `RuntimeError`. Nothing here panics on input.

use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyKeyError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use waymark_datasets::cache::{cached_path, collect_or_reuse, data_dir};
use waymark_datasets::npz::{read_npz, val_path};
use waymark_datasets::settings::{COLLECTOR_VERSION, CollectSettings, D4RL_ACTION_NOISE, DatasetKind};
use waymark_datasets::{Dataset, DatasetError, Matrix};
use waymark_envs::mjcf::maze_mjcf;
use waymark_envs::vector::VectorError;
use waymark_envs::{AutoresetMode, Env, EnvError, Info, MazeEnv, ResetOptions, VectorEnv};
use waymark_registry::{DatasetKindError, EnvSpec, Registry, RegistryError};

fn env_error(error: EnvError) -> PyErr {
    match error {
        EnvError::NeedsReset => PyRuntimeError::new_err(error.to_string()),
        _ => PyValueError::new_err(error.to_string()),
    }
}

fn vector_error(error: VectorError) -> PyErr {
    let message = error.to_string();
    match error.source {
        EnvError::NeedsReset => PyRuntimeError::new_err(message),
        _ => PyValueError::new_err(message),
    }
}

fn registry_error(error: RegistryError) -> PyErr {
    match error {
        RegistryError::UnknownId { .. } | RegistryError::UnknownMaze { .. } => PyKeyError::new_err(error.to_string()),
        _ => PyValueError::new_err(error.to_string()),
    }
}

fn dataset_error(error: DatasetError) -> PyErr {
    PyValueError::new_err(error.to_string())
}

/// The registry of built-in mazes, `maze_files` and the `WAYMARK_MAZES` directory, as the CLI
/// loads it.
fn registry(maze_files: Vec<PathBuf>) -> PyResult<Registry> {
    Registry::load(&maze_files).map_err(registry_error)
}

fn spec_of(id: &str, maze_files: Vec<PathBuf>) -> PyResult<EnvSpec> {
    registry(maze_files)?.spec(id).map_err(registry_error)
}

/// Every registered env id.
#[pyfunction]
#[pyo3(signature = (maze_files = Vec::new()))]
fn env_ids(maze_files: Vec<PathBuf>) -> PyResult<Vec<String>> {
    Ok(registry(maze_files)?.ids())
}

/// The env spec of `id` as JSON (maze, robot, tasks, time limit, success radius, dataset kind).
#[pyfunction]
#[pyo3(signature = (id, maze_files = Vec::new()))]
fn spec_json(id: &str, maze_files: Vec<PathBuf>) -> PyResult<String> {
    serde_json::to_string(&spec_of(id, maze_files)?).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// One episode's info as the single-env API returns it. The keys are the CLI's (`success`,
/// `goal_xy`, `task`, `elapsed_steps`, the extras) plus OGBench's `goal`: the observation of
/// the robot standing at the goal.
fn info_dict<'py>(py: Python<'py>, info: &Info) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    dict.set_item("success", info.success)?;
    dict.set_item("goal", PyArray1::from_slice(py, &info.goal_obs))?;
    dict.set_item("goal_xy", PyArray1::from_slice(py, &info.goal_xy))?;
    dict.set_item("task", info.task)?;
    dict.set_item("elapsed_steps", info.elapsed_steps)?;
    for (name, value) in &info.extras {
        dict.set_item(*name, *value)?;
    }
    Ok(dict)
}

/// Several infos as columns (one array per key, a row per info), the layout of Gymnasium's
/// vector infos; the masks are the Python side's.
fn info_columns<'py>(py: Python<'py>, infos: &[&Info], obs_dim: usize) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    let n = infos.len();
    dict.set_item("success", PyArray1::from_iter(py, infos.iter().map(|i| i.success)))?;
    let goals: Vec<f64> = infos.iter().flat_map(|i| i.goal_obs.iter().copied()).collect();
    dict.set_item("goal", rows(py, n, obs_dim, goals)?)?;
    dict.set_item("goal_xy", rows(py, n, 2, infos.iter().flat_map(|i| i.goal_xy).collect())?)?;
    dict.set_item("task", PyArray1::from_iter(py, infos.iter().map(|i| i.task as i64)))?;
    dict.set_item("elapsed_steps", PyArray1::from_iter(py, infos.iter().map(|i| i.elapsed_steps as i64)))?;
    if let Some(first) = infos.first() {
        for name in first.extras.keys() {
            dict.set_item(*name, PyArray1::from_iter(py, infos.iter().map(|i| i.extras.get(name).copied().unwrap_or(f64::NAN))))?;
        }
    }
    Ok(dict)
}

/// A row-major (rows, cols) float64 array.
fn rows<'py>(py: Python<'py>, n: usize, cols: usize, data: Vec<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    Array2::from_shape_vec((n, cols), data).map(|a| a.into_pyarray(py)).map_err(|e| PyValueError::new_err(e.to_string()))
}

fn reset_options(task: Option<usize>) -> ResetOptions {
    ResetOptions { task }
}

/// What a single-env step returns: (obs, reward, terminated, truncated, info).
type StepResult<'py> = (Bound<'py, PyArray1<f64>>, f64, bool, bool, Bound<'py, PyDict>);

/// One waymark env: `waymark.WaymarkEnv` holds one and gives it Gymnasium's interface.
#[pyclass(module = "waymark._waymark")]
struct NativeEnv {
    env: Mutex<MazeEnv>,
    spec: EnvSpec,
}

/// The value behind `mutex`. A panic while stepping is a bug, and an env is plain data: keep
/// using it rather than poison every later call.
fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl NativeEnv {
    fn lock(&self) -> MutexGuard<'_, MazeEnv> {
        lock(&self.env)
    }
}

#[pymethods]
impl NativeEnv {
    #[new]
    #[pyo3(signature = (id, maze_files = Vec::new()))]
    fn new(id: &str, maze_files: Vec<PathBuf>) -> PyResult<NativeEnv> {
        let spec = spec_of(id, maze_files)?;
        let env = spec.make().map_err(env_error)?;
        Ok(NativeEnv { env: Mutex::new(env), spec })
    }

    #[getter]
    fn id(&self) -> &str {
        &self.spec.id
    }

    #[getter]
    fn spec_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.spec).map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// (low, high) of the observation space.
    fn observation_bounds<'py>(&self, py: Python<'py>) -> (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>) {
        let env = self.lock();
        let space = env.observation_space();
        (PyArray1::from_slice(py, &space.low), PyArray1::from_slice(py, &space.high))
    }

    /// (low, high) of the action space.
    fn action_bounds<'py>(&self, py: Python<'py>) -> (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>) {
        let env = self.lock();
        let space = env.action_space();
        (PyArray1::from_slice(py, &space.low), PyArray1::from_slice(py, &space.high))
    }

    #[getter]
    fn max_episode_steps(&self) -> usize {
        self.lock().max_episode_steps()
    }

    #[getter]
    fn num_tasks(&self) -> usize {
        self.lock().num_tasks()
    }

    /// Seconds of simulated time per env step.
    #[getter]
    fn control_dt(&self) -> f64 {
        self.lock().control_dt()
    }

    /// The MJCF model the env simulates (what a renderer loads).
    #[getter]
    fn model_xml(&self) -> String {
        let config = &self.spec.config;
        maze_mjcf(&config.maze.grid, config.robot, config.walls)
    }

    /// The physics state now: (qpos, qvel).
    fn state<'py>(&self, py: Python<'py>) -> (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>) {
        let env = self.lock();
        (PyArray1::from_slice(py, env.qpos()), PyArray1::from_slice(py, env.qvel()))
    }

    #[pyo3(signature = (seed = None, task = None))]
    fn reset<'py>(&self, py: Python<'py>, seed: Option<u64>, task: Option<usize>) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyDict>)> {
        let (obs, info) = self.lock().reset(seed, &reset_options(task)).map_err(env_error)?;
        Ok((obs.into_pyarray(py), info_dict(py, &info)?))
    }

    /// One step: (obs, reward, terminated, truncated, info).
    fn step<'py>(&self, py: Python<'py>, action: PyReadonlyArray1<'py, f64>) -> PyResult<StepResult<'py>> {
        let action = action.as_slice().map_err(|e| PyValueError::new_err(e.to_string()))?;
        let step = self.lock().step(action).map_err(env_error)?;
        let info = info_dict(py, &step.info)?;
        Ok((step.obs.into_pyarray(py), step.reward, step.terminated, step.truncated, info))
    }
}

fn autoreset_mode(name: &str) -> PyResult<AutoresetMode> {
    match name {
        // The values of Gymnasium's `AutoresetMode`.
        "NextStep" => Ok(AutoresetMode::NextStep),
        "SameStep" => Ok(AutoresetMode::SameStep),
        "Disabled" => Ok(AutoresetMode::Disabled),
        other => Err(PyValueError::new_err(format!("unknown autoreset mode {other:?}: NextStep, SameStep or Disabled"))),
    }
}

/// `num_envs` copies of one env stepped in lock-step on Rust threads, the GIL released:
/// `waymark.WaymarkVectorEnv` holds one.
#[pyclass(module = "waymark._waymark")]
struct NativeVectorEnv {
    envs: Mutex<VectorEnv<MazeEnv>>,
    num_envs: usize,
    obs_dim: usize,
    action_dim: usize,
}

/// What a vector step returns to Python: obs, rewards, terminated, truncated, the infos as
/// columns, and (same-step autoreset) the indices, observations and infos of the episodes
/// that ended.
type VectorStepResult<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyDict>,
    Vec<usize>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyDict>,
);

/// What a masked vector reset returns: the indices reset, their observations, their infos as
/// columns.
type VectorResetResult<'py> = (Vec<usize>, Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>);

impl NativeVectorEnv {
    fn lock(&self) -> MutexGuard<'_, VectorEnv<MazeEnv>> {
        lock(&self.envs)
    }
}

#[pymethods]
impl NativeVectorEnv {
    #[new]
    #[pyo3(signature = (id, num_envs, autoreset_mode, maze_files = Vec::new()))]
    fn new(id: &str, num_envs: usize, autoreset_mode: &str, maze_files: Vec<PathBuf>) -> PyResult<NativeVectorEnv> {
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        let mode = self::autoreset_mode(autoreset_mode)?;
        let spec = spec_of(id, maze_files)?;
        let envs = (0..num_envs).map(|_| spec.make()).collect::<Result<Vec<_>, _>>().map_err(env_error)?;
        let (obs_dim, action_dim) = (envs[0].observation_space().dim(), envs[0].action_space().dim());
        Ok(NativeVectorEnv { envs: Mutex::new(VectorEnv::new(envs, mode)), num_envs, obs_dim, action_dim })
    }

    /// Resets the sub-envs whose entry of `mask` is true, sub-env `i` with `seeds[i]` and
    /// `tasks[i]`: (the indices reset, their observations, their infos as columns).
    fn reset<'py>(&self, py: Python<'py>, seeds: Vec<Option<u64>>, tasks: Vec<Option<usize>>, mask: Vec<bool>) -> PyResult<VectorResetResult<'py>> {
        let n = self.num_envs;
        if seeds.len() != n || tasks.len() != n || mask.len() != n {
            return Err(PyValueError::new_err(format!(
                "{} seeds, {} tasks and {} mask entries for {n} sub-envs",
                seeds.len(),
                tasks.len(),
                mask.len()
            )));
        }
        let resets: Vec<_> = (0..n).map(|i| mask[i].then(|| (seeds[i], reset_options(tasks[i])))).collect();
        let results = py.detach(|| self.lock().reset_some(&resets)).map_err(vector_error)?;
        let (indices, done): (Vec<usize>, Vec<(Vec<f64>, Info)>) = results.into_iter().enumerate().filter_map(|(i, r)| r.map(|r| (i, r))).unzip();
        let obs = rows(py, done.len(), self.obs_dim, done.iter().flat_map(|(obs, _)| obs.iter().copied()).collect())?;
        let infos: Vec<&Info> = done.iter().map(|(_, info)| info).collect();
        Ok((indices, obs, info_columns(py, &infos, self.obs_dim)?))
    }

    /// One lock-step of every sub-env with its row of `actions` (num_envs, action_dim).
    fn step<'py>(&self, py: Python<'py>, actions: PyReadonlyArray2<'py, f64>) -> PyResult<VectorStepResult<'py>> {
        let actions = actions.as_array();
        let shape = actions.shape();
        if shape != [self.num_envs, self.action_dim] {
            return Err(PyValueError::new_err(format!(
                "actions have shape {shape:?}; this vector env takes ({}, {})",
                self.num_envs, self.action_dim
            )));
        }
        let rows_in: Vec<Vec<f64>> = actions.outer_iter().map(|row| row.to_vec()).collect();
        let step = py.detach(|| self.lock().step(&rows_in)).map_err(vector_error)?;
        let n = self.num_envs;
        let obs = rows(py, n, self.obs_dim, step.obs.concat())?;
        let infos: Vec<&Info> = step.infos.iter().collect();
        let ended: Vec<usize> = (0..n).filter(|&i| step.finals[i].is_some()).collect();
        let finals: Vec<_> = step.finals.iter().flatten().collect();
        let final_obs = rows(py, finals.len(), self.obs_dim, finals.iter().flat_map(|f| f.obs.iter().copied()).collect())?;
        let final_infos: Vec<&Info> = finals.iter().map(|f| &f.info).collect();
        Ok((
            obs,
            step.rewards.into_pyarray(py),
            step.terminated.into_pyarray(py),
            step.truncated.into_pyarray(py),
            info_columns(py, &infos, self.obs_dim)?,
            ended,
            final_obs,
            info_columns(py, &final_infos, self.obs_dim)?,
        ))
    }
}

fn dataset_kind(name: Option<&str>) -> PyResult<Option<DatasetKind>> {
    name.map(|name| {
        DatasetKind::ALL
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or_else(|| PyValueError::new_err(format!("unknown dataset kind {name:?}: play, diverse or navigate")))
    })
    .transpose()
}

/// Collects a dataset with the scripted oracle, or reuses the cached file with the same env
/// and settings (the CLI's `collect` and cache); returns a dict of what happened.
#[pyfunction]
#[pyo3(signature = (id, kind = None, episodes = 1000, steps = 1000, noise = D4RL_ACTION_NOISE, seed = 0, out = None, force = false, maze_files = Vec::new()))]
#[allow(clippy::too_many_arguments)]
fn collect<'py>(
    py: Python<'py>,
    id: &str,
    kind: Option<&str>,
    episodes: usize,
    steps: usize,
    noise: f64,
    seed: u64,
    out: Option<PathBuf>,
    force: bool,
    maze_files: Vec<PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    let spec = spec_of(id, maze_files)?;
    let kind = match spec.dataset_kind(dataset_kind(kind)?) {
        Ok(kind) => kind,
        Err(DatasetKindError::Unbound { id }) => {
            return Err(PyValueError::new_err(format!("{id} is bound to no dataset kind: pass kind='play', 'diverse' or 'navigate'")));
        }
        Err(contradiction) => return Err(PyValueError::new_err(contradiction.to_string())),
    };
    if episodes == 0 || steps == 0 {
        return Err(PyValueError::new_err("episodes and steps must be at least 1"));
    }
    if !(noise.is_finite() && noise >= 0.0) {
        return Err(PyValueError::new_err(format!("noise is {noise}; it must be a finite number >= 0")));
    }
    let settings = CollectSettings { kind, episodes, steps, noise, seed, collector_version: COLLECTOR_VERSION };
    let path = match out {
        Some(path) => path,
        None => cached_path(&data_dir().map_err(dataset_error)?, id, &settings),
    };
    if path.extension().and_then(|e| e.to_str()) != Some("npz") {
        return Err(PyValueError::new_err(format!("{}: the output must be a .npz file", path.display())));
    }
    let stats = py.detach(|| collect_or_reuse(id, &spec.config, &settings, &path, force, &|| {})).map_err(dataset_error)?;
    let report = PyDict::new(py);
    report.set_item("id", id)?;
    report.set_item("kind", kind.name())?;
    report.set_item("val_path", val_path(&path))?;
    report.set_item("path", path)?;
    report.set_item("reused", stats.is_none())?;
    if let Some(stats) = stats {
        report.set_item("rows", stats.rows)?;
        report.set_item("transitions", stats.transitions)?;
        report.set_item("seconds", stats.seconds)?;
        report.set_item("steps_per_second", stats.steps_per_second)?;
    }
    Ok(report)
}

fn matrix<'py>(py: Python<'py>, m: &Matrix) -> PyResult<Bound<'py, PyArray2<f32>>> {
    Array2::from_shape_vec((m.rows(), m.cols()), m.data().to_vec()).map(|a| a.into_pyarray(py)).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// The arrays of a `.npz` dataset (waymark's or OGBench's), checked as `waymark dataset`
/// reads them: `observations`, `actions`, `qpos`, `qvel`, `goals` (float32 rows, the last three
/// when the file has them), `terminals` (bool, the last row of each trajectory) and
/// `metadata` (JSON text or None).
#[pyfunction]
fn read_dataset<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    if path.extension().and_then(|e| e.to_str()) != Some("npz") {
        return Err(PyValueError::new_err(format!(
            "{}: the Python package reads .npz datasets (waymark's, OGBench's); D4RL's HDF5 needs the CLI",
            path.display()
        )));
    }
    let data: Dataset = py.detach(|| read_npz(&path)).map_err(dataset_error)?;
    let arrays = PyDict::new(py);
    arrays.set_item("observations", matrix(py, data.observations())?)?;
    arrays.set_item("actions", matrix(py, data.actions())?)?;
    arrays.set_item("terminals", data.trajectory_end_flags().into_pyarray(py))?;
    for (key, m) in [("qpos", data.qpos()), ("qvel", data.qvel()), ("goals", data.goals())] {
        if let Some(m) = m {
            arrays.set_item(key, matrix(py, m)?)?;
        }
    }
    let metadata = data.metadata.as_ref().map(serde_json::to_string).transpose().map_err(|e| PyValueError::new_err(e.to_string()))?;
    arrays.set_item("metadata", metadata)?;
    Ok(arrays)
}

/// The validation twin of a dataset path (`x.npz` -> `x-val.npz`).
#[pyfunction]
fn validation_path(path: PathBuf) -> PathBuf {
    val_path(&path)
}

/// The cache path `collect` uses for `id` with these settings (whether or not it exists).
#[pyfunction]
#[pyo3(signature = (id, kind, episodes = 1000, steps = 1000, noise = D4RL_ACTION_NOISE, seed = 0))]
fn cache_path(id: &str, kind: &str, episodes: usize, steps: usize, noise: f64, seed: u64) -> PyResult<PathBuf> {
    let kind = dataset_kind(Some(kind))?.expect("a name was given");
    let settings = CollectSettings { kind, episodes, steps, noise, seed, collector_version: COLLECTOR_VERSION };
    Ok(cached_path(&data_dir().map_err(dataset_error)?, id, &settings))
}

#[pymodule]
fn _waymark(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<NativeEnv>()?;
    m.add_class::<NativeVectorEnv>()?;
    m.add_function(wrap_pyfunction!(env_ids, m)?)?;
    m.add_function(wrap_pyfunction!(spec_json, m)?)?;
    m.add_function(wrap_pyfunction!(collect, m)?)?;
    m.add_function(wrap_pyfunction!(read_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(validation_path, m)?)?;
    m.add_function(wrap_pyfunction!(cache_path, m)?)?;
    m.add("COLLECTOR_VERSION", COLLECTOR_VERSION)?;
    m.add("D4RL_ACTION_NOISE", D4RL_ACTION_NOISE)?;
    Ok(())
}
