//! `waymark maze validate|show|random-tasks`: maze files and what the registry made of them.

use std::path::{Path, PathBuf};

use clap::Subcommand;
use serde::Serialize;
use serde_json::json;
use waymark_envs::MazeFile;
use waymark_envs::maze::CellIdx;
use waymark_envs::tasks::{RANDOM_TASK_COUNT, RANDOM_TASK_SEED, random_task_pairs};
use waymark_registry::{EnvId, MazeSource, Registry, read_maze_file};

#[derive(Subcommand)]
pub enum MazeCommand {
    /// Check a maze file: rectangular grid, closed outer wall, one S and one G, every free cell
    /// reachable, a name no other registered maze has. Exits 1 with the line and column of the
    /// first problem.
    Validate {
        file: PathBuf,
        /// Print one JSON object {ok, file, ...}; on failure {ok: false, error, line, column}.
        #[arg(long)]
        json: bool,
    },
    /// Print a maze with the BFS distance (in cells) of every free cell from the start cell.
    Show {
        /// A maze file, a registered env id (antmaze-medium-v0) or a maze name (medium).
        maze: String,
        /// Print one JSON object: grid rows, distances, start, goal, diameter, S->G path length.
        #[arg(long)]
        json: bool,
    },
    /// Print the Random-AntMaze start/goal pairs of a maze as JSON, in the format of
    /// envs/mazes/random/<maze>.json (`waymark maze random-tasks medium > envs/mazes/random/medium.json`).
    RandomTasks {
        /// A maze file, a registered env id or a maze name.
        maze: String,
    },
}

pub fn run(command: MazeCommand, registry: &Registry) -> anyhow::Result<()> {
    match command {
        MazeCommand::Validate { file, json } => validate(registry, &file, json),
        MazeCommand::Show { maze, json } => show(registry, &maze, json),
        MazeCommand::RandomTasks { maze } => random_tasks(registry, &maze),
    }
}

/// A maze named on the command line: a maze file (an existing file or a `.toml` path), else a
/// registered env id, else a registered maze name.
fn resolve_maze(registry: &Registry, arg: &str) -> anyhow::Result<(MazeFile, MazeSource)> {
    let path = Path::new(arg);
    if path.is_file() || path.extension().is_some_and(|ext| ext == "toml") {
        return Ok((read_maze_file(path)?, MazeSource::File(path.to_path_buf())));
    }
    let registered = if arg.parse::<EnvId>().is_ok() { registry.env(arg)?.maze } else { registry.maze(arg)? };
    Ok((registered.maze.clone(), registered.source.clone()))
}

fn validate(registry: &Registry, file: &Path, json: bool) -> anyhow::Result<()> {
    // Registering into a copy of the registry checks the name against every registered maze too.
    let mut scratch = registry.clone();
    match scratch.register_file(file) {
        Ok(registered) => {
            let grid = &registered.maze.grid;
            let ids: Vec<String> = registered.envs().map(|env| env.id.to_string()).collect();
            if json {
                let report = json!({
                    "ok": true,
                    "file": file,
                    "name": registered.name(),
                    "rows": grid.rows(),
                    "cols": grid.cols(),
                    "free_cells": grid.num_free(),
                    "ids": ids,
                });
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                println!(
                    "{}: ok: maze `{}`, {} x {}, {} free cells; registers {}",
                    file.display(),
                    registered.name(),
                    grid.rows(),
                    grid.cols(),
                    grid.num_free(),
                    ids.join(", ")
                );
            }
            Ok(())
        }
        Err(error) => {
            if json {
                let (line, column) = error.position().unzip();
                let report = json!({
                    "ok": false,
                    "file": file,
                    "error": error.to_string(),
                    "line": line,
                    "column": column,
                });
                println!("{}", serde_json::to_string_pretty(&report)?);
            }
            Err(error.into())
        }
    }
}

/// What `maze show` reports.
#[derive(Serialize)]
struct MazeView {
    name: String,
    /// The maze file; `null` for built-in mazes.
    #[serde(rename = "file")]
    source: MazeSource,
    rows: usize,
    cols: usize,
    free_cells: usize,
    /// The grid rows as in maze files, row 0 first.
    grid: Vec<String>,
    start: CellIdx,
    goal: CellIdx,
    play_goal_cells: Vec<CellIdx>,
    /// BFS distance from the start cell, in cells, row by row; `null` for walls.
    distances: Vec<Vec<Option<u32>>>,
    /// The longest shortest path between two free cells.
    diameter: u32,
    /// Shortest path from S to G, in cells.
    start_goal_path: Option<u32>,
}

impl MazeView {
    fn new(maze: &MazeFile, source: MazeSource) -> MazeView {
        let grid = &maze.grid;
        let from_start = grid.distance_map(grid.start());
        MazeView {
            name: maze.name.clone(),
            source,
            rows: grid.rows(),
            cols: grid.cols(),
            free_cells: grid.num_free(),
            grid: grid.to_text().lines().map(str::to_string).collect(),
            start: grid.start(),
            goal: grid.goal(),
            play_goal_cells: maze.play_goal_cells(),
            distances: (0..grid.rows()).map(|i| (0..grid.cols()).map(|j| from_start.get((i, j))).collect()).collect(),
            diameter: grid.diameter(),
            start_goal_path: grid.path_length(grid.start(), grid.goal()),
        }
    }

    fn print_text(&self) {
        println!(
            "{} ({}): {} x {}, {} free cells, start {:?}, goal {:?}, S->G path {} cells, diameter {} cells",
            self.name,
            self.source,
            self.rows,
            self.cols,
            self.free_cells,
            self.start,
            self.goal,
            self.start_goal_path.map_or("-".to_string(), |p| p.to_string()),
            self.diameter
        );
        for row in &self.grid {
            println!("{row}");
        }
        println!("\nBFS distance from the start {:?}, in cells:", self.start);
        // Every cell is as wide as the largest distance plus a space, so walls join into solid
        // bars and the numbers line up in columns.
        let width = self.distances.iter().flatten().flatten().max().map_or(1, |d| d.to_string().len()) + 1;
        for row in &self.distances {
            let line: String = row
                .iter()
                .map(|d| match d {
                    Some(d) => format!("{d:>width$}"),
                    None => "#".repeat(width),
                })
                .collect();
            println!("{line}");
        }
    }
}

fn show(registry: &Registry, arg: &str, json: bool) -> anyhow::Result<()> {
    let (maze, source) = resolve_maze(registry, arg)?;
    let view = MazeView::new(&maze, source);
    if json {
        println!("{}", serde_json::to_string_pretty(&view)?);
    } else {
        view.print_text();
    }
    Ok(())
}

fn random_tasks(registry: &Registry, arg: &str) -> anyhow::Result<()> {
    let (maze, _) = resolve_maze(registry, arg)?;
    // The rule itself, not the checked-in list, so the output can regenerate that list.
    let pairs = random_task_pairs(&maze.grid, RANDOM_TASK_SEED, RANDOM_TASK_COUNT);
    println!("{}", serde_json::to_string_pretty(&pairs)?);
    Ok(())
}
