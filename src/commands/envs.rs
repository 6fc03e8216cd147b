//! `waymark envs list|describe`: what is registered, and what one env is.

use clap::Subcommand;
use serde::Serialize;
use waymark_envs::tasks::{D4RL_GOAL_NOISE, TaskPair};
use waymark_envs::{Env, Robot, TaskSet};
use waymark_registry::{DatasetKind, EnvSpec, Family, MazeSource, RegisteredEnv, Registry};

#[derive(Subcommand)]
pub enum EnvsCommand {
    /// List every registered env id, grouped by maze and family.
    List {
        /// Print one JSON array of {id, maze, family, robot, dataset, file} objects.
        #[arg(long)]
        json: bool,
    },
    /// Describe one env: grid, time limit, success radius, spaces, tasks and its full spec.
    Describe {
        /// An env id, e.g. antmaze-medium-v0.
        id: String,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: EnvsCommand, registry: &Registry) -> anyhow::Result<()> {
    match command {
        EnvsCommand::List { json } => list(registry, json),
        EnvsCommand::Describe { id, json } => describe(registry, &id, json),
    }
}

/// One row of `envs list`.
#[derive(Serialize)]
struct ListedEnv {
    id: String,
    maze: String,
    family: Family,
    robot: Robot,
    dataset: Option<DatasetKind>,
    /// The user maze file; `null` for built-in mazes.
    #[serde(rename = "file")]
    source: MazeSource,
}

impl ListedEnv {
    fn new(env: &RegisteredEnv<'_>) -> ListedEnv {
        ListedEnv {
            id: env.id.to_string(),
            maze: env.maze.name().to_string(),
            family: env.family,
            robot: env.family.robot(),
            dataset: env.family.dataset(),
            source: env.maze.source.clone(),
        }
    }
}

fn list(registry: &Registry, json: bool) -> anyhow::Result<()> {
    if json {
        let rows: Vec<ListedEnv> = registry.envs().map(|env| ListedEnv::new(&env)).collect();
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    for maze in registry.mazes() {
        let grid = &maze.maze.grid;
        println!("{} ({}; {} x {}, {} free cells)", maze.name(), maze.source, grid.rows(), grid.cols(), grid.num_free());
        for env in maze.envs() {
            println!("  {:<16} {}", env.family.name(), env.id);
        }
    }
    Ok(())
}

/// What `envs describe` reports.
#[derive(Serialize)]
struct EnvDescription {
    id: String,
    maze: String,
    family: Family,
    /// The user maze file; `null` for built-in mazes.
    #[serde(rename = "file")]
    source: MazeSource,
    robot: Robot,
    rows: usize,
    cols: usize,
    free_cells: usize,
    episode_steps: usize,
    success_radius: f64,
    /// Simulated seconds per env step.
    control_dt: f64,
    obs_dim: usize,
    action_dim: usize,
    dataset: Option<DatasetKind>,
    tasks: TaskDescription,
    spec: EnvSpec,
}

#[derive(Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
enum TaskDescription {
    /// One task: start at the start cell, goal in the goal cell plus U(0, goal_noise) m per axis.
    D4rl {
        start_cell: (usize, usize),
        goal_cell: (usize, usize),
        start_xy: [f64; 2],
        goal_cell_xy: [f64; 2],
        goal_noise: f64,
        path_cells: Option<u32>,
    },
    /// Fixed pairs cycled in order over episodes.
    Cycle { pairs: Vec<PairDescription> },
}

#[derive(Serialize)]
struct PairDescription {
    #[serde(flatten)]
    pair: TaskPair,
    /// Shortest path between the two cells, in cells.
    path_cells: Option<u32>,
}

impl EnvDescription {
    fn new(env: &RegisteredEnv<'_>) -> anyhow::Result<EnvDescription> {
        let spec = env.spec();
        // Dimensions and control dt come from the built env itself, not from a second table.
        let made = spec.make()?;
        let grid = made.grid();
        let tasks = match &spec.config.tasks {
            TaskSet::D4rl => TaskDescription::D4rl {
                start_cell: grid.start(),
                goal_cell: grid.goal(),
                start_xy: grid.cell_center(grid.start()),
                goal_cell_xy: grid.cell_center(grid.goal()),
                goal_noise: D4RL_GOAL_NOISE,
                path_cells: grid.path_length(grid.start(), grid.goal()),
            },
            TaskSet::Cycle { pairs } => TaskDescription::Cycle {
                pairs: pairs.iter().map(|&pair| PairDescription { pair, path_cells: grid.path_length(pair.start_cell, pair.goal_cell) }).collect(),
            },
        };
        Ok(EnvDescription {
            id: spec.id.clone(),
            maze: env.maze.name().to_string(),
            family: env.family,
            source: env.maze.source.clone(),
            robot: made.robot(),
            rows: grid.rows(),
            cols: grid.cols(),
            free_cells: grid.num_free(),
            episode_steps: made.max_episode_steps(),
            success_radius: spec.config.success_radius,
            control_dt: made.control_dt(),
            obs_dim: made.observation_space().dim(),
            action_dim: made.action_space().dim(),
            dataset: spec.dataset,
            tasks,
            spec,
        })
    }

    fn print_text(&self) -> anyhow::Result<()> {
        println!("{}", self.id);
        println!("  maze            {} ({})", self.maze, self.source);
        println!("  family          {}", self.family.name());
        println!("  robot           {}", self.robot.name());
        println!("  grid            {} x {}, {} free cells", self.rows, self.cols, self.free_cells);
        println!("  episode steps   {}", self.episode_steps);
        println!("  success radius  {} m", self.success_radius);
        println!("  control dt      {} s", self.control_dt);
        println!("  observation     {} numbers", self.obs_dim);
        println!("  action          {} numbers in [-1, 1]", self.action_dim);
        println!("  dataset         {}", self.dataset.map_or("none", DatasetKind::name));
        match &self.tasks {
            TaskDescription::D4rl { start_cell, goal_cell, goal_noise, path_cells, .. } => {
                println!(
                    "  task            D4RL: start cell {start_cell:?}, goal cell {goal_cell:?} + U(0, {goal_noise}) m \
                     per axis, path {} cells",
                    cells(*path_cells)
                );
            }
            TaskDescription::Cycle { pairs } => {
                println!("  tasks           {} start/goal pairs, cycled in order:", pairs.len());
                for (k, PairDescription { pair, path_cells }) in pairs.iter().enumerate() {
                    println!("    {k:>3}  {:?} -> {:?}  path {} cells", pair.start_cell, pair.goal_cell, cells(*path_cells));
                }
            }
        }
        println!("spec (JSON):\n{}", serde_json::to_string_pretty(&self.spec)?);
        Ok(())
    }
}

fn cells(path: Option<u32>) -> String {
    path.map_or("-".to_string(), |p| p.to_string())
}

fn describe(registry: &Registry, id: &str, json: bool) -> anyhow::Result<()> {
    let description = EnvDescription::new(&registry.env(id)?)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&description)?);
        Ok(())
    } else {
        description.print_text()
    }
}
