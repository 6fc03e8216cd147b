//! The registry: an explicit list of mazes (built-ins first, then user maze files), each of which
//! registers one env id per [`Family`]. No link-time registration: what is registered is what
//! [`Registry::load`] read, in that order.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Serialize;
use thiserror::Error;
use waymark_envs::maze::{BUILTIN_MAZES, builtin_maze, line_col};
use waymark_envs::{EnvError, MazeEnv, MazeError, MazeFile};

use crate::family::Family;
use crate::id::{EnvId, EnvIdError};
use crate::spec::EnvSpec;
use crate::suggest::nearest;

/// The environment variable naming a directory of user maze files (`*.toml`).
pub const MAZE_DIR_VAR: &str = "WAYMARK_MAZES";

/// How many near matches an unknown-name error lists.
const SUGGESTIONS: usize = 3;

/// Where a registered maze came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MazeSource {
    /// One of the mazes shipped in the binary (`envs/mazes/`).
    Builtin,
    /// A user maze file, as its path was given.
    File(PathBuf),
}

impl MazeSource {
    /// The maze file's path; `None` for built-ins.
    pub fn file(&self) -> Option<&Path> {
        match self {
            MazeSource::Builtin => None,
            MazeSource::File(path) => Some(path),
        }
    }
}

impl fmt::Display for MazeSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MazeSource::Builtin => write!(f, "built-in"),
            MazeSource::File(path) => write!(f, "{}", path.display()),
        }
    }
}

/// Serialises as the maze file's path, or `null` for built-ins.
impl Serialize for MazeSource {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        self.file().serialize(serializer)
    }
}

// Errors carry their causes in the message rather than as `source()`: the CLI prints the whole
// chain, and a cause in both places would print twice.
#[derive(Debug, Error)]
pub enum RegistryError {
    #[error(transparent)]
    InvalidId(#[from] EnvIdError),
    #[error("unknown env id `{id}`; did you mean {}? (`waymark envs list` shows every id)", quoted_list(.suggestions))]
    UnknownId { id: String, suggestions: Vec<String> },
    #[error("unknown maze `{name}`; did you mean {}? (`waymark envs list` shows every maze)", quoted_list(.suggestions))]
    UnknownMaze { name: String, suggestions: Vec<String> },
    #[error("{}: {error}", .path.display())]
    MazeFile { path: PathBuf, error: MazeError },
    #[error("cannot read maze file {}: {error}", .path.display())]
    ReadMazeFile { path: PathBuf, error: std::io::Error },
    #[error("cannot read the maze directory {} (named by {var}): {error}", .dir.display(), var = MAZE_DIR_VAR)]
    ReadMazeDir { dir: PathBuf, error: std::io::Error },
    #[error("maze name `{name}` of {second} is already taken ({first}); rename one (a maze's name makes its env ids)")]
    NameClash { name: String, first: MazeSource, second: MazeSource },
    #[error("maze `{name}` of {file} does not make valid env ids: {error}")]
    MazeName { name: String, file: MazeSource, error: EnvIdError },
    #[error("cannot make `{id}`: {error}")]
    Make { id: String, error: EnvError },
}

impl RegistryError {
    /// The (line, column) in a maze file that the error points at, if it has one.
    pub fn position(&self) -> Option<(usize, usize)> {
        match self {
            RegistryError::MazeFile { error, .. } => Some((error.line, error.column)),
            _ => None,
        }
    }
}

/// "`a`, `b` or `c`".
fn quoted_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("`{s}`")).collect();
    match quoted.split_last() {
        None => "nothing (the registry is empty)".to_string(),
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
    }
}

/// One maze and the env ids it registers.
#[derive(Clone, Debug)]
pub struct RegisteredMaze {
    pub maze: MazeFile,
    pub source: MazeSource,
    ids: Vec<(EnvId, Family)>,
    /// The file's canonical path, so the same file reached twice (by `--maze-file` and through
    /// the maze directory) registers once instead of clashing with itself.
    canonical_path: Option<PathBuf>,
}

impl RegisteredMaze {
    pub fn name(&self) -> &str {
        &self.maze.name
    }

    /// The maze's envs, one per family, in [`Family::ALL`] order.
    pub fn envs(&self) -> impl Iterator<Item = RegisteredEnv<'_>> {
        self.ids.iter().map(move |(id, family)| RegisteredEnv { id, family: *family, maze: self })
    }
}

/// One registered env id: a maze in a family.
#[derive(Clone, Copy, Debug)]
pub struct RegisteredEnv<'a> {
    pub id: &'a EnvId,
    pub family: Family,
    pub maze: &'a RegisteredMaze,
}

impl RegisteredEnv<'_> {
    pub fn spec(&self) -> EnvSpec {
        EnvSpec { id: self.id.to_string(), config: self.family.config(&self.maze.maze), dataset: self.family.dataset() }
    }
}

/// The registered mazes and their env ids.
#[derive(Clone, Debug)]
pub struct Registry {
    mazes: Vec<RegisteredMaze>,
}

/// The largest maze file read: a 200 x 200 grid (the largest allowed) takes 40 kB.
const MAX_MAZE_FILE_BYTES: u64 = 1 << 20;

/// Reads and validates one maze file; errors name the file (and the line and column).
pub fn read_maze_file(path: &Path) -> Result<MazeFile, RegistryError> {
    let read_error = |error| RegistryError::ReadMazeFile { path: path.to_path_buf(), error };
    let maze_error = |line, column, message| RegistryError::MazeFile { path: path.to_path_buf(), error: MazeError { line, column, message } };
    let size = std::fs::metadata(path).map_err(read_error)?.len();
    if size > MAX_MAZE_FILE_BYTES {
        return Err(maze_error(
            1,
            1,
            format!("the file has {size} bytes; maze files are at most {MAX_MAZE_FILE_BYTES} (a 200 x 200 grid takes 40 kB)"),
        ));
    }
    let bytes = std::fs::read(path).map_err(read_error)?;
    let text = String::from_utf8(bytes).map_err(|e| {
        let valid = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        let valid = std::str::from_utf8(valid).expect("the prefix is valid");
        let (line, column) = line_col(valid, valid.len());
        let byte = e.as_bytes()[valid.len()];
        maze_error(line, column, format!("byte 0x{byte:02x} is not UTF-8 text: maze files are UTF-8 (ASCII grids)"))
    })?;
    MazeFile::parse(&text).map_err(|error| RegistryError::MazeFile { path: path.to_path_buf(), error })
}

impl Registry {
    /// The built-in mazes only.
    pub fn builtin() -> Registry {
        let mut registry = Registry { mazes: Vec::new() };
        for (name, _) in BUILTIN_MAZES {
            let maze = builtin_maze(name).expect("BUILTIN_MAZES lists its own names");
            registry.register(maze, MazeSource::Builtin).unwrap_or_else(|e| panic!("built-in maze {name} does not register: {e}"));
        }
        registry
    }

    /// The built-in mazes, then every file of `maze_files`, then every `*.toml` in the directory
    /// named by `WAYMARK_MAZES` (when set and not empty).
    pub fn load(maze_files: &[PathBuf]) -> Result<Registry, RegistryError> {
        let maze_dir = std::env::var_os(MAZE_DIR_VAR).filter(|dir| !dir.is_empty()).map(PathBuf::from);
        Registry::load_from(maze_files, maze_dir.as_deref())
    }

    /// [`Registry::load`] with the maze directory given explicitly instead of read from the
    /// environment.
    pub fn load_from(maze_files: &[PathBuf], maze_dir: Option<&Path>) -> Result<Registry, RegistryError> {
        let mut registry = Registry::builtin();
        for path in maze_files {
            registry.register_file(path)?;
        }
        if let Some(dir) = maze_dir {
            registry.register_dir(dir)?;
        }
        Ok(registry)
    }

    /// Registers every `*.toml` file of `dir` (the `WAYMARK_MAZES` directory), in file-name order.
    fn register_dir(&mut self, dir: &Path) -> Result<(), RegistryError> {
        let read_error = |error| RegistryError::ReadMazeDir { dir: dir.to_path_buf(), error };
        let mut paths = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(read_error)? {
            let path = entry.map_err(read_error)?.path();
            if path.extension().is_some_and(|ext| ext == "toml") && path.is_file() {
                paths.push(path);
            }
        }
        paths.sort();
        for path in &paths {
            self.register_file(path)?;
        }
        Ok(())
    }

    /// Reads, validates and registers a maze file. Registering the same file again is a no-op.
    pub fn register_file(&mut self, path: &Path) -> Result<&RegisteredMaze, RegistryError> {
        let canonical = std::fs::canonicalize(path).map_err(|error| RegistryError::ReadMazeFile { path: path.to_path_buf(), error })?;
        if let Some(k) = self.mazes.iter().position(|m| m.canonical_path.as_ref() == Some(&canonical)) {
            return Ok(&self.mazes[k]);
        }
        let maze = read_maze_file(path)?;
        self.push(maze, MazeSource::File(path.to_path_buf()), Some(canonical))
    }

    /// Registers a maze under all families; its name must be new.
    pub fn register(&mut self, maze: MazeFile, source: MazeSource) -> Result<&RegisteredMaze, RegistryError> {
        self.push(maze, source, None)
    }

    fn push(&mut self, maze: MazeFile, source: MazeSource, canonical_path: Option<PathBuf>) -> Result<&RegisteredMaze, RegistryError> {
        if let Some(k) = self.mazes.iter().position(|m| m.maze.name == maze.name) {
            // The very same maze (a built-in's own file, say) is already there: nothing to add.
            if self.mazes[k].maze == maze {
                return Ok(&self.mazes[k]);
            }
            let first = self.mazes[k].source.clone();
            return Err(RegistryError::NameClash { name: maze.name, first, second: source });
        }
        let ids = Family::ALL
            .iter()
            .map(|&family| family.env_id(&maze.name).map(|id| (id, family)))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|error| RegistryError::MazeName { name: maze.name.clone(), file: source.clone(), error })?;
        self.mazes.push(RegisteredMaze { maze, source, ids, canonical_path });
        Ok(self.mazes.last().expect("just pushed"))
    }

    /// The mazes in registration order.
    pub fn mazes(&self) -> &[RegisteredMaze] {
        &self.mazes
    }

    /// Every registered env, maze by maze.
    pub fn envs(&self) -> impl Iterator<Item = RegisteredEnv<'_>> {
        self.mazes.iter().flat_map(RegisteredMaze::envs)
    }

    /// Every registered env id, maze by maze.
    pub fn ids(&self) -> Vec<String> {
        self.envs().map(|env| env.id.to_string()).collect()
    }

    /// The maze named `name`; an unknown name gets the nearest names in the error.
    pub fn maze(&self, name: &str) -> Result<&RegisteredMaze, RegistryError> {
        self.mazes.iter().find(|m| m.name() == name).ok_or_else(|| RegistryError::UnknownMaze {
            name: name.to_string(),
            suggestions: nearest(name, self.mazes.iter().map(RegisteredMaze::name), SUGGESTIONS),
        })
    }

    /// The env registered as `id`; a malformed id gets a grammar error, an unknown one the
    /// nearest known ids.
    pub fn env(&self, id: &str) -> Result<RegisteredEnv<'_>, RegistryError> {
        let parsed: EnvId = id.parse()?;
        self.envs().find(|env| *env.id == parsed).ok_or_else(|| {
            let known = self.ids();
            RegistryError::UnknownId { id: id.to_string(), suggestions: nearest(id, known.iter().map(String::as_str), SUGGESTIONS) }
        })
    }

    pub fn spec(&self, id: &str) -> Result<EnvSpec, RegistryError> {
        self.env(id).map(|env| env.spec())
    }

    pub fn make(&self, id: &str) -> Result<MazeEnv, RegistryError> {
        self.spec(id)?.make().map_err(|error| RegistryError::Make { id: id.to_string(), error })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::family::DatasetKind;
    use waymark_envs::{Env, Robot, TaskSet};

    /// A fresh directory under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> TempDir {
            let dir = std::env::temp_dir().join(format!("waymark-registry-{}-{tag}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            TempDir(dir)
        }

        fn write(&self, file: &str, text: &str) -> PathBuf {
            let path = self.0.join(file);
            std::fs::write(&path, text).unwrap();
            path
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn maze_text(name: &str) -> String {
        format!("name = \"{name}\"\nepisode_steps = 300\ngrid = \"\"\"\n#####\n#S.G#\n#####\n\"\"\"\n")
    }

    #[test]
    fn a_builtin_maze_file_registers_as_itself() {
        let mut registry = Registry::builtin();
        let medium = waymark_envs::maze::builtin_maze("medium").unwrap();
        registry.register(medium, MazeSource::File(PathBuf::from("envs/mazes/medium.toml"))).unwrap();
        assert_eq!(registry.mazes().len(), 4);
    }

    #[test]
    fn every_builtin_maze_has_every_family() {
        let ids = Registry::builtin().ids();
        assert_eq!(ids.len(), 4 * 8);
        for maze in ["medium", "large", "ultra", "extreme"] {
            for id in [
                format!("antmaze-{maze}-v0"),
                format!("antmaze-{maze}-play-v0"),
                format!("antmaze-{maze}-diverse-v0"),
                format!("antmaze-{maze}-navigate-v0"),
                format!("random-antmaze-{maze}-v0"),
                format!("pointmaze-{maze}-v0"),
                format!("pointmaze-{maze}-navigate-v0"),
                format!("random-pointmaze-{maze}-v0"),
            ] {
                assert!(ids.contains(&id), "{id} missing from {ids:?}");
            }
        }
    }

    #[test]
    fn families_set_robot_tasks_and_dataset() {
        let registry = Registry::builtin();
        let spec = registry.spec("antmaze-ultra-v0").unwrap();
        assert_eq!((spec.config.robot, spec.config.max_episode_steps), (Robot::Ant, 2000));
        assert_eq!((spec.config.tasks.clone(), spec.dataset), (TaskSet::D4rl, None));
        assert_eq!(spec.config.success_radius, 0.5);

        let play = registry.spec("antmaze-ultra-play-v0").unwrap();
        assert_eq!(play.dataset, Some(DatasetKind::Play));
        assert_eq!(play.config, spec.config, "play ids are the same env");
        assert_eq!(registry.spec("antmaze-ultra-diverse-v0").unwrap().dataset, Some(DatasetKind::Diverse));
        let navigate = registry.spec("antmaze-ultra-navigate-v0").unwrap();
        assert_eq!((navigate.dataset, &navigate.config), (Some(DatasetKind::Navigate), &spec.config));
        let point_navigate = registry.spec("pointmaze-large-navigate-v0").unwrap();
        assert_eq!((point_navigate.dataset, point_navigate.config.robot), (Some(DatasetKind::Navigate), Robot::Point));

        let random = registry.spec("random-antmaze-medium-v0").unwrap();
        assert!(matches!(&random.config.tasks, TaskSet::Cycle { pairs } if pairs.len() == 50));

        let point = registry.spec("pointmaze-large-v0").unwrap();
        assert_eq!((point.config.robot, point.config.success_radius), (Robot::Point, 1.0));
    }

    #[test]
    fn a_spec_round_trips_through_json_and_makes_its_env() {
        let spec = Registry::builtin().spec("pointmaze-medium-v0").unwrap();
        let json = serde_json::to_string(&spec).unwrap();
        let back: EnvSpec = serde_json::from_str(&json).unwrap();
        assert_eq!(back, spec);
        let env = back.make().unwrap();
        assert_eq!((env.observation_space().dim(), env.action_space().dim()), (2, 2));
        assert_eq!(env.max_episode_steps(), 1000);
    }

    #[test]
    fn unknown_names_get_the_nearest_ones() {
        let registry = Registry::builtin();
        let e = registry.spec("antmaze-mediun-v0").unwrap_err();
        let RegistryError::UnknownId { suggestions, .. } = &e else { panic!("{e}") };
        assert_eq!(suggestions.len(), 3);
        assert_eq!(suggestions[0], "antmaze-medium-v0");
        assert!(e.to_string().contains("did you mean `antmaze-medium-v0`, "), "{e}");

        let RegistryError::UnknownId { suggestions, .. } = registry.spec("antmaze-medium-v1").unwrap_err() else { panic!() };
        assert_eq!(suggestions[0], "antmaze-medium-v0");

        let e = registry.spec("antmaze-medium").unwrap_err();
        assert!(matches!(e, RegistryError::InvalidId(EnvIdError::MissingVersion { .. })), "{e}");

        let e = registry.maze("ultar").unwrap_err();
        assert!(matches!(&e, RegistryError::UnknownMaze { suggestions, .. } if suggestions[0] == "ultra"), "{e}");
    }

    #[test]
    fn user_mazes_register_from_files_and_directories() {
        let dir = TempDir::new("user");
        let corridor = dir.write("corridor.toml", &maze_text("corridor"));
        dir.write("loop.toml", &maze_text("loop"));
        dir.write("notes.txt", "not a maze");
        // The same file by --maze-file and through the directory registers once.
        let registry = Registry::load_from(std::slice::from_ref(&corridor), Some(&dir.0)).unwrap();
        let names: Vec<&str> = registry.mazes().iter().map(RegisteredMaze::name).collect();
        assert_eq!(names, ["medium", "large", "ultra", "extreme", "corridor", "loop"]);
        assert_eq!(registry.maze("corridor").unwrap().source, MazeSource::File(corridor));

        let spec = registry.spec("antmaze-loop-v0").unwrap();
        assert_eq!((spec.config.max_episode_steps, spec.config.maze.grid.cols()), (300, 5));
        for id in ["antmaze-corridor-play-v0", "random-antmaze-loop-v0", "pointmaze-corridor-v0"] {
            assert!(registry.spec(id).is_ok(), "{id}");
        }
    }

    #[test]
    fn files_that_are_not_utf8_or_too_large_are_named_with_a_place() {
        let dir = TempDir::new("bytes");
        let path = dir.0.join("latin1.toml");
        std::fs::write(&path, b"name = \"t\"\n# caf\xe9\ngrid = \"#\"\n").unwrap();
        let e = read_maze_file(&path).unwrap_err();
        assert_eq!(e.position(), Some((2, 6)), "{e}");
        assert!(e.to_string().contains("latin1.toml") && e.to_string().contains("0xe9 is not UTF-8"), "{e}");
        let big = dir.0.join("big.toml");
        std::fs::write(&big, vec![b'#'; (MAX_MAZE_FILE_BYTES + 1) as usize]).unwrap();
        assert!(read_maze_file(&big).unwrap_err().to_string().contains("at most"));
    }

    #[test]
    fn name_clashes_name_both_files() {
        let dir = TempDir::new("clash");
        let medium = dir.write("my-medium.toml", &maze_text("medium"));
        let e = Registry::load_from(std::slice::from_ref(&medium), None).unwrap_err();
        let message = e.to_string();
        assert!(matches!(e, RegistryError::NameClash { .. }), "{message}");
        assert!(message.contains(&medium.display().to_string()) && message.contains("built-in"), "{message}");

        let a = dir.write("a.toml", &maze_text("twin"));
        let b = dir.write("b.toml", &maze_text("twin").replace("300", "400"));
        let message = Registry::load_from(&[a.clone(), b.clone()], None).unwrap_err().to_string();
        assert!(message.contains(&a.display().to_string()) && message.contains(&b.display().to_string()), "{message}");
    }

    #[test]
    fn bad_maze_files_report_path_line_and_column() {
        let dir = TempDir::new("bad");
        let bad = dir.write("bad.toml", "name = \"bad\"\ngrid = \"\"\"\n#####\n#S.G#\n#.x.#\n#####\n\"\"\"\n");
        let e = Registry::load_from(&[], Some(&dir.0)).unwrap_err();
        assert_eq!(e.position(), Some((5, 3)), "{e}");
        assert!(e.to_string().starts_with(&format!("{}: line 5, column 3: unknown cell 'x'", bad.display())), "{e}");

        let e = Registry::load_from(&[dir.0.join("missing.toml")], None).unwrap_err();
        assert!(matches!(e, RegistryError::ReadMazeFile { .. }), "{e}");
        let e = Registry::load_from(&[], Some(&dir.0.join("no-such-dir"))).unwrap_err();
        assert!(matches!(e, RegistryError::ReadMazeDir { .. }) && e.to_string().contains(MAZE_DIR_VAR), "{e}");
    }
}
