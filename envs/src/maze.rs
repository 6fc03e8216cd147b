//! Maze grids: parsing (ASCII grids inside a small TOML file), cell/world coordinates, BFS distances
//! and wall boxes.
//!
//! Conventions follow D4RL and OGBench (reference notes §3.2, §5.2): cells are 4 m squares, cell
//! `(i, j)` (row `i`, column `j`) is centred at world `(4j - 4, 4i - 4)`, so the usual start cell
//! `(1, 1)` is the origin. Row index grows with +y. A grid file lists row 0 first.

use std::collections::VecDeque;
use std::fmt;

use serde::{Deserialize, Serialize};

/// Side of one maze cell in metres (D4RL `maze_size_scaling`).
pub const CELL_SIZE: f64 = 4.0;
/// Height of the wall boxes in metres (4 x 4 x 2 m boxes, D4RL/OGBench).
pub const WALL_HEIGHT: f64 = 2.0;

/// One grid cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Cell {
    /// `#`
    Wall,
    /// `.`
    Free,
    /// `S`: the evaluation start cell (exactly one).
    Start,
    /// `G`: the evaluation goal cell (exactly one).
    Goal,
    /// `g`: a goal candidate for "play" datasets (D4RL's `G` cells of the data maps).
    PlayGoal,
}

impl Cell {
    /// The character used for this cell in maze files.
    pub fn symbol(self) -> char {
        match self {
            Cell::Wall => '#',
            Cell::Free => '.',
            Cell::Start => 'S',
            Cell::Goal => 'G',
            Cell::PlayGoal => 'g',
        }
    }

    fn from_symbol(c: char) -> Option<Cell> {
        Some(match c {
            '#' => Cell::Wall,
            '.' => Cell::Free,
            'S' => Cell::Start,
            'G' => Cell::Goal,
            'g' => Cell::PlayGoal,
            _ => return None,
        })
    }

    pub fn is_free(self) -> bool {
        self != Cell::Wall
    }
}

/// A cell index `(row, column)`.
pub type CellIdx = (usize, usize);

/// A problem found while reading a maze file, with its 1-based position in the file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MazeError {
    pub line: usize,
    pub column: usize,
    pub message: String,
}

impl fmt::Display for MazeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}, column {}: {}", self.line, self.column, self.message)
    }
}

impl std::error::Error for MazeError {}

/// A rectangular maze with a closed outer wall, one start and one goal, every free cell reachable.
/// Only [`MazeGrid::parse`] and [`MazeFile::parse`] build one, so these properties always hold.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MazeGrid {
    rows: usize,
    cols: usize,
    cells: Vec<Cell>,
    start: CellIdx,
    goal: CellIdx,
}

/// The most rows or columns a grid may have: 200 x 200 cells are 800 x 800 m, fifty times
/// AntMaze-Ultra's area, and keep every BFS over the grid within milliseconds.
pub const MAX_GRID_SIDE: usize = 200;
/// The longest episode a maze file may ask for (D4RL's largest mazes use 1000 steps, OGBench's
/// giant ones 4000).
pub const MAX_EPISODE_STEPS: usize = 100_000;
/// The largest success radius a maze file may ask for: half a cell, beyond which a goal counts
/// as reached from the next cell.
pub const MAX_SUCCESS_RADIUS: f64 = CELL_SIZE / 2.0;

impl MazeGrid {
    /// Parses an ASCII grid. `first_line` and `first_column` are where the grid text starts in its
    /// file (1-based), so errors point at the right place.
    pub fn parse(text: &str, first_line: usize, first_column: usize) -> Result<MazeGrid, MazeError> {
        let at = |row: usize, col: usize, message: String| MazeError {
            line: first_line + row,
            column: if row == 0 { first_column + col } else { col + 1 },
            message,
        };
        let lines: Vec<&str> = text.split('\n').map(|l| l.trim_end_matches('\r')).collect();
        // Leading and trailing blank lines are layout (TOML multi-line strings), not maze rows.
        let skip = lines.iter().take_while(|l| l.trim().is_empty()).count();
        let end = lines.len() - lines.iter().rev().take_while(|l| l.trim().is_empty()).count();
        if skip >= end {
            return Err(at(0, 0, "the grid is empty".into()));
        }
        let rows_text = &lines[skip..end];
        let cols = rows_text[0].chars().count();
        if rows_text.len() > MAX_GRID_SIDE || cols > MAX_GRID_SIDE {
            return Err(at(
                skip,
                0,
                format!(
                    "the grid is {} x {cols} cells; at most {MAX_GRID_SIDE} x {MAX_GRID_SIDE} are allowed (D4RL's largest is 12 x 16)",
                    rows_text.len()
                ),
            ));
        }
        let mut cells = Vec::with_capacity(rows_text.len() * cols);
        let (mut starts, mut goals) = (Vec::new(), Vec::new());
        for (r, line) in rows_text.iter().enumerate() {
            let row = r + skip;
            let n = line.chars().count();
            if n != cols {
                return Err(at(row, n.min(cols), format!("row {r} has {n} cells but row 0 has {cols}: the grid must be rectangular")));
            }
            for (c, ch) in line.chars().enumerate() {
                let cell = Cell::from_symbol(ch)
                    .ok_or_else(|| at(row, c, format!("unknown cell {ch:?}; use '#' wall, '.' free, 'S' start, 'G' goal, 'g' play goal")))?;
                let border = r == 0 || c == 0 || r + 1 == rows_text.len() || c + 1 == cols;
                if border && cell != Cell::Wall {
                    return Err(at(row, c, format!("cell ({r}, {c}) is on the border and must be a wall '#': the outer wall must be closed")));
                }
                match cell {
                    Cell::Start => starts.push((row, c, (r, c))),
                    Cell::Goal => goals.push((row, c, (r, c))),
                    _ => {}
                }
                cells.push(cell);
            }
        }
        let rows = rows_text.len();
        if rows < 3 || cols < 3 {
            return Err(at(skip, 0, format!("the grid is {rows} x {cols}; it needs at least 3 x 3 cells")));
        }
        let one = |found: &[(usize, usize, CellIdx)], what: &str, sym: char| -> Result<CellIdx, MazeError> {
            match found {
                [(_, _, idx)] => Ok(*idx),
                [] => Err(at(skip, 0, format!("the grid has no {what} cell '{sym}'; it needs exactly one"))),
                [_, (line, col, _), ..] => Err(at(*line, *col, format!("a second {what} cell '{sym}'; the grid needs exactly one"))),
            }
        };
        let start = one(&starts, "start", 'S')?;
        let goal = one(&goals, "goal", 'G')?;
        let grid = MazeGrid { rows, cols, cells, start, goal };
        let dist = grid.bfs_distances(start);
        if let Some(cell) = grid.free_cells().find(|&c| dist[grid.index(c)].is_none()) {
            return Err(at(
                cell.0 + skip,
                cell.1,
                format!("cell ({}, {}) cannot be reached from the start {:?}; wall it off or connect it", cell.0, cell.1, start),
            ));
        }
        Ok(grid)
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    pub fn start(&self) -> CellIdx {
        self.start
    }

    pub fn goal(&self) -> CellIdx {
        self.goal
    }

    fn index(&self, (i, j): CellIdx) -> usize {
        i * self.cols + j
    }

    /// The cell at `(i, j)`; outside the grid counts as wall.
    pub fn cell(&self, (i, j): CellIdx) -> Cell {
        if i < self.rows && j < self.cols { self.cells[i * self.cols + j] } else { Cell::Wall }
    }

    pub fn is_free(&self, idx: CellIdx) -> bool {
        self.cell(idx).is_free()
    }

    /// All non-wall cells, row by row.
    pub fn free_cells(&self) -> impl Iterator<Item = CellIdx> + '_ {
        (0..self.rows).flat_map(move |i| (0..self.cols).map(move |j| (i, j))).filter(|&c| self.is_free(c))
    }

    pub fn num_free(&self) -> usize {
        self.free_cells().count()
    }

    /// The `g` cells, row by row.
    pub fn play_goal_cells(&self) -> Vec<CellIdx> {
        self.free_cells().filter(|&c| self.cell(c) == Cell::PlayGoal).collect()
    }

    /// World xy of a cell centre.
    pub fn cell_center(&self, (i, j): CellIdx) -> [f64; 2] {
        [CELL_SIZE * j as f64 - CELL_SIZE, CELL_SIZE * i as f64 - CELL_SIZE]
    }

    /// The cell containing world point `xy` (nearest centre, OGBench's `xy_to_ij`); `None` outside
    /// the grid.
    pub fn cell_of(&self, xy: [f64; 2]) -> Option<CellIdx> {
        let j = ((xy[0] + CELL_SIZE) / CELL_SIZE + 0.5).floor();
        let i = ((xy[1] + CELL_SIZE) / CELL_SIZE + 0.5).floor();
        if i < 0.0 || j < 0.0 || i as usize >= self.rows || j as usize >= self.cols {
            return None;
        }
        Some((i as usize, j as usize))
    }

    /// The 4-neighbours of a cell that are free, in OGBench's order (up, left, down, right in index
    /// terms: (-1,0), (0,-1), (1,0), (0,1)).
    pub fn free_neighbours(&self, (i, j): CellIdx) -> impl Iterator<Item = CellIdx> + '_ {
        const STEPS: [(isize, isize); 4] = [(-1, 0), (0, -1), (1, 0), (0, 1)];
        STEPS.iter().filter_map(move |&(di, dj)| {
            let n = (i.checked_add_signed(di)?, j.checked_add_signed(dj)?);
            self.is_free(n).then_some(n)
        })
    }

    /// BFS distances (in cells) from `from` to every cell; `None` for walls and unreachable cells.
    /// Indexed by `i * cols + j`; see [`MazeGrid::distance_map`] for a friendlier view.
    fn bfs_distances(&self, from: CellIdx) -> Vec<Option<u32>> {
        let mut dist = vec![None; self.cells.len()];
        if !self.is_free(from) {
            return dist;
        }
        dist[self.index(from)] = Some(0);
        let mut queue = VecDeque::from([from]);
        while let Some(c) = queue.pop_front() {
            let d = dist[self.index(c)].unwrap_or(0);
            for n in self.free_neighbours(c) {
                let k = self.index(n);
                if dist[k].is_none() {
                    dist[k] = Some(d + 1);
                    queue.push_back(n);
                }
            }
        }
        dist
    }

    /// BFS distances from `from`.
    pub fn distance_map(&self, from: CellIdx) -> DistanceMap {
        DistanceMap { cols: self.cols, dist: self.bfs_distances(from) }
    }

    /// Shortest path length in cells between two free cells.
    pub fn path_length(&self, a: CellIdx, b: CellIdx) -> Option<u32> {
        self.distance_map(a).get(b)
    }

    /// The longest shortest path between any two free cells, exactly, by iFUB (Crescenzi et
    /// al. 2013): BFS from a central cell `u` sorts the cells into levels; the cells of the
    /// outermost levels get their eccentricity computed until the best found exceeds what any
    /// two cells nearer `u` can be apart (twice their level). On mazes this takes a few BFS
    /// instead of one per free cell (an open 300 x 300 room: seconds became milliseconds).
    pub fn diameter(&self) -> u32 {
        let Some(any) = self.free_cells().next() else { return 0 };
        let farthest = |dist: &[Option<u32>]| -> (usize, u32) {
            dist.iter().enumerate().filter_map(|(k, d)| d.map(|d| (k, d))).max_by_key(|&(k, d)| (d, std::cmp::Reverse(k))).unwrap_or((0, 0))
        };
        let cell = |k: usize| (k / self.cols, k % self.cols);
        // Sweeps from four far cells (r1 far from any cell, r2 farthest from r1, r3 farthest
        // from the cell most central to those two, r4 farthest from r3); u is the cell whose
        // farthest of the four is nearest: a centre, so the levels are few. On a grid several
        // shortest paths cross, and a midpoint of one sweep alone can be a far corner.
        let (r1, _) = farthest(&self.bfs_distances(any));
        let from_r1 = self.bfs_distances(cell(r1));
        let (r2, d12) = farthest(&from_r1);
        let from_r2 = self.bfs_distances(cell(r2));
        let central = |maps: &[&Vec<Option<u32>>]| -> usize {
            (0..self.cells.len())
                .filter_map(|k| maps.iter().map(|m| m[k]).collect::<Option<Vec<u32>>>().map(|d| (k, d.into_iter().max().unwrap_or(0))))
                .min_by_key(|&(k, d)| (d, k))
                .map_or(r1, |(k, _)| k)
        };
        let (r3, _) = farthest(&self.bfs_distances(cell(central(&[&from_r1, &from_r2]))));
        let from_r3 = self.bfs_distances(cell(r3));
        let (r4, d34) = farthest(&from_r3);
        let from_r4 = self.bfs_distances(cell(r4));
        let u = central(&[&from_r1, &from_r2, &from_r3, &from_r4]);
        let from_u = self.bfs_distances(cell(u));
        let (_, ecc_u) = farthest(&from_u);
        let mut levels: Vec<Vec<usize>> = vec![Vec::new(); ecc_u as usize + 1];
        for (k, d) in from_u.iter().enumerate() {
            if let Some(d) = d {
                levels[*d as usize].push(k);
            }
        }
        let mut best = d12.max(d34).max(ecc_u);
        for level in (1..=ecc_u).rev() {
            // The pairs not yet seen both lie within `level` of u: at most 2 level apart.
            if best >= 2 * level {
                break;
            }
            for &k in &levels[level as usize] {
                best = best.max(farthest(&self.bfs_distances(cell(k))).1);
            }
        }
        best
    }

    /// The grid as text, row 0 first (the maze-file layout).
    pub fn to_text(&self) -> String {
        let mut s = String::with_capacity(self.rows * (self.cols + 1));
        for i in 0..self.rows {
            s.extend((0..self.cols).map(|j| self.cell((i, j)).symbol()));
            s.push('\n');
        }
        s
    }

    /// One box per wall cell, `(centre xyz, half-size xyz)`: D4RL's layout.
    pub fn wall_boxes_per_cell(&self) -> Vec<WallBox> {
        (0..self.rows).flat_map(|i| (0..self.cols).map(move |j| (i, j))).filter(|&c| !self.is_free(c)).map(|c| WallBox::cells(self, c, c)).collect()
    }

    /// Wall cells merged into few boxes covering exactly the same volume: greedy maximal
    /// rectangles, each grown right then down, row-major. Fewer geoms means fewer broad-phase
    /// pairs per physics step.
    pub fn wall_boxes_merged(&self) -> Vec<WallBox> {
        let mut used = vec![false; self.cells.len()];
        let wall = |c: CellIdx, used: &Vec<bool>| !self.is_free(c) && !used[self.index(c)];
        let mut boxes = Vec::new();
        for i in 0..self.rows {
            for j in 0..self.cols {
                if !wall((i, j), &used) {
                    continue;
                }
                let mut j1 = j;
                while j1 + 1 < self.cols && wall((i, j1 + 1), &used) {
                    j1 += 1;
                }
                let mut i1 = i;
                while i1 + 1 < self.rows && (j..=j1).all(|jj| wall((i1 + 1, jj), &used)) {
                    i1 += 1;
                }
                for ii in i..=i1 {
                    for jj in j..=j1 {
                        used[self.index((ii, jj))] = true;
                    }
                }
                boxes.push(WallBox::cells(self, (i, j), (i1, j1)));
            }
        }
        boxes
    }
}

/// BFS distances from one cell.
#[derive(Clone, Debug)]
pub struct DistanceMap {
    cols: usize,
    dist: Vec<Option<u32>>,
}

impl DistanceMap {
    pub fn get(&self, (i, j): CellIdx) -> Option<u32> {
        if j >= self.cols { None } else { self.dist.get(i * self.cols + j).copied().flatten() }
    }

    pub fn max(&self) -> u32 {
        self.dist.iter().flatten().copied().max().unwrap_or(0)
    }
}

/// An axis-aligned wall box in world coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallBox {
    pub center: [f64; 3],
    pub half_size: [f64; 3],
}

impl WallBox {
    /// The box covering cells `a ..= b` (inclusive corners).
    fn cells(grid: &MazeGrid, a: CellIdx, b: CellIdx) -> WallBox {
        let [x0, y0] = grid.cell_center(a);
        let [x1, y1] = grid.cell_center(b);
        let h = CELL_SIZE / 2.0;
        WallBox {
            center: [(x0 + x1) / 2.0, (y0 + y1) / 2.0, WALL_HEIGHT / 2.0],
            half_size: [(x1 - x0) / 2.0 + h, (y1 - y0) / 2.0 + h, WALL_HEIGHT / 2.0],
        }
    }
}

/// A maze file: a TOML document with the grid and per-maze settings.
///
/// ```toml
/// name = "my-maze"          # ids become antmaze-my-maze-v0, pointmaze-my-maze-v0, ...
/// episode_steps = 1000      # optional; default 1000
/// success_radius = 0.5      # optional; metres, default 0.5 for the ant (the point uses 1.0)
/// eval_goal_in_play_goals = false  # optional; also use G as a play-data goal
/// grid = """
/// ######
/// #S..g#
/// #.##.#
/// #g..G#
/// ######
/// """
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MazeFile {
    pub name: String,
    pub episode_steps: usize,
    /// Ant success radius in metres; `None` = the robot's default.
    pub success_radius: Option<f64>,
    pub eval_goal_in_play_goals: bool,
    #[serde(with = "grid_text")]
    pub grid: MazeGrid,
}

mod grid_text {
    use super::MazeGrid;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(grid: &MazeGrid, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&grid.to_text())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<MazeGrid, D::Error> {
        let text = String::deserialize(d)?;
        MazeGrid::parse(&text, 1, 1).map_err(serde::de::Error::custom)
    }
}

/// The raw TOML shape; `grid` is spanned so grid errors point into the file.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMazeFile {
    name: toml::Spanned<String>,
    episode_steps: Option<toml::Spanned<usize>>,
    success_radius: Option<toml::Spanned<f64>>,
    #[serde(default)]
    eval_goal_in_play_goals: bool,
    grid: toml::Spanned<String>,
}

/// Episode steps when a maze file names none (D4RL's AntMaze).
const DEFAULT_EPISODE_STEPS: usize = 1000;

/// 1-based (line, column) of byte offset `pos` in `text`.
pub fn line_col(text: &str, pos: usize) -> (usize, usize) {
    let before = &text[..pos.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

impl MazeFile {
    /// Parses and validates a maze file; every error carries a line and column.
    pub fn parse(text: &str) -> Result<MazeFile, MazeError> {
        let raw: RawMazeFile = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map_or((1, 1), |s| line_col(text, s.start));
            MazeError { line, column, message: e.message().to_string() }
        })?;
        // Errors about a value point at the value itself.
        let error_at = |span: std::ops::Range<usize>, message: String| {
            let (line, column) = line_col(text, span.start);
            MazeError { line, column, message }
        };
        let name = raw.name.get_ref();
        if name.is_empty() || !name.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_') {
            return Err(error_at(
                raw.name.span(),
                format!("name {name:?} must be non-empty lowercase letters, digits or '_' (it becomes part of env ids)"),
            ));
        }
        let span = raw.grid.span();
        // The value starts at the opening quotes; TOML drops a newline right after `"""`.
        let opening = &text[span.start..];
        let quote_len = if opening.starts_with("\"\"\"") || opening.starts_with("'''") { 3 } else { 1 };
        let mut content_start = span.start + quote_len;
        if quote_len == 3 && text[content_start..].starts_with('\n') {
            content_start += 1;
        } else if quote_len == 3 && text[content_start..].starts_with("\r\n") {
            content_start += 2;
        }
        let (line, column) = line_col(text, content_start);
        let grid = MazeGrid::parse(raw.grid.get_ref(), line, column)?;
        if let Some(steps) = &raw.episode_steps
            && !(1..=MAX_EPISODE_STEPS).contains(steps.get_ref())
        {
            return Err(error_at(steps.span(), format!("episode_steps must be between 1 and {MAX_EPISODE_STEPS}, got {}", steps.get_ref())));
        }
        if let Some(r) = &raw.success_radius
            && !(r.get_ref().is_finite() && *r.get_ref() > 0.0 && *r.get_ref() <= MAX_SUCCESS_RADIUS)
        {
            return Err(error_at(
                r.span(),
                format!("success_radius must be a positive number of metres up to {MAX_SUCCESS_RADIUS} (half a cell), got {}", r.get_ref()),
            ));
        }
        Ok(MazeFile {
            name: raw.name.into_inner(),
            episode_steps: raw.episode_steps.map_or(DEFAULT_EPISODE_STEPS, toml::Spanned::into_inner),
            success_radius: raw.success_radius.map(toml::Spanned::into_inner),
            eval_goal_in_play_goals: raw.eval_goal_in_play_goals,
            grid,
        })
    }

    /// Goal cells for play datasets: the `g` cells, plus `G` when the file says so; every free
    /// cell when the maze marks none.
    pub fn play_goal_cells(&self) -> Vec<CellIdx> {
        let mut cells = self.grid.play_goal_cells();
        if self.eval_goal_in_play_goals {
            cells.push(self.grid.goal());
            cells.sort_unstable();
        }
        if cells.is_empty() {
            cells = self.grid.free_cells().collect();
        }
        cells
    }
}

/// The mazes that ship with waymark, as maze files embedded in the binary.
pub const BUILTIN_MAZES: [(&str, &str); 4] = [
    ("medium", include_str!("../mazes/medium.toml")),
    ("large", include_str!("../mazes/large.toml")),
    ("ultra", include_str!("../mazes/ultra.toml")),
    ("extreme", include_str!("../mazes/extreme.toml")),
];

/// Parses one of [`BUILTIN_MAZES`].
pub fn builtin_maze(name: &str) -> Option<MazeFile> {
    BUILTIN_MAZES
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, text)| MazeFile::parse(text).unwrap_or_else(|e| panic!("built-in maze {name} is invalid: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn maze(grid: &str) -> Result<MazeFile, MazeError> {
        MazeFile::parse(&format!("name = \"t\"\ngrid = \"\"\"\n{grid}\"\"\"\n"))
    }

    #[test]
    fn builtin_mazes_match_the_reference_sizes() {
        // (rows, cols, free cells, play goal cells, S->G path) from the reference notes §3.1, §4.2.
        let expect = [
            ("medium", 8, 8, 26, 3, None),
            ("large", 9, 12, 46, 7, None),
            ("ultra", 12, 16, 89, 21, Some(22)),
            ("extreme", 16, 24, 176, 40, Some(42)),
        ];
        for (name, rows, cols, free, play, path) in expect {
            let m = builtin_maze(name).unwrap();
            assert_eq!((m.grid.rows(), m.grid.cols(), m.grid.num_free()), (rows, cols, free), "{name}");
            assert_eq!(m.play_goal_cells().len(), play, "{name}");
            assert_eq!(m.grid.start(), (1, 1), "{name}");
            if let Some(p) = path {
                assert_eq!(m.grid.path_length(m.grid.start(), m.grid.goal()), Some(p), "{name}");
            }
        }
        assert_eq!(builtin_maze("medium").unwrap().grid.goal(), (6, 6));
        assert_eq!(builtin_maze("large").unwrap().grid.goal(), (7, 9));
        assert_eq!(builtin_maze("ultra").unwrap().grid.goal(), (10, 14));
        assert_eq!(builtin_maze("extreme").unwrap().grid.diameter(), 42);
    }

    #[test]
    fn coordinates_follow_d4rl() {
        let m = builtin_maze("medium").unwrap().grid;
        assert_eq!(m.cell_center((1, 1)), [0.0, 0.0]);
        assert_eq!(m.cell_center((6, 6)), [20.0, 20.0]);
        assert_eq!(m.cell_of([1.9, -1.9]), Some((1, 1)));
        assert_eq!(m.cell_of([2.1, 0.0]), Some((1, 2)));
        assert_eq!(m.cell_of([-100.0, 0.0]), None);
    }

    #[test]
    fn merged_walls_cover_exactly_the_wall_cells() {
        for (name, _) in BUILTIN_MAZES {
            let g = builtin_maze(name).unwrap().grid;
            let per_cell = g.wall_boxes_per_cell();
            let merged = g.wall_boxes_merged();
            assert!(merged.len() * 2 < per_cell.len(), "{name}: {} vs {}", merged.len(), per_cell.len());
            let area = |b: &[WallBox]| b.iter().map(|w| 4.0 * w.half_size[0] * w.half_size[1]).sum::<f64>();
            assert!((area(&merged) - area(&per_cell)).abs() < 1e-9, "{name}");
            // Every wall cell centre is inside exactly one merged box; no free cell centre is.
            for i in 0..g.rows() {
                for j in 0..g.cols() {
                    let [x, y] = g.cell_center((i, j));
                    let inside =
                        merged.iter().filter(|b| (x - b.center[0]).abs() < b.half_size[0] && (y - b.center[1]).abs() < b.half_size[1]).count();
                    assert_eq!(inside, usize::from(!g.is_free((i, j))), "{name} ({i},{j})");
                }
            }
        }
    }

    #[test]
    fn errors_name_line_and_column() {
        let e = maze("#####\n#S.G#\n#.x.#\n#####\n").unwrap_err();
        assert_eq!((e.line, e.column), (5, 3), "{e}");
        assert!(e.message.contains("unknown cell 'x'"), "{e}");

        let e = maze("#####\n#S.G#\n#..#\n#####\n").unwrap_err();
        assert_eq!(e.line, 5, "{e}");
        assert!(e.message.contains("rectangular"), "{e}");

        let e = maze("#####\n#S.G.\n#####\n").unwrap_err();
        assert_eq!((e.line, e.column), (4, 5), "{e}");
        assert!(e.message.contains("outer wall"), "{e}");

        let e = maze("#####\n#S.G#\n#S..#\n#####\n").unwrap_err();
        assert_eq!((e.line, e.column), (5, 2), "{e}");
        assert!(e.message.contains("second start"), "{e}");

        let e = maze("#####\n#S..#\n#####\n").unwrap_err();
        assert!(e.message.contains("no goal"), "{e}");

        let e = maze("######\n#S.#.#\n#.G#.#\n######\n").unwrap_err();
        assert_eq!((e.line, e.column), (4, 5), "{e}");
        assert!(e.message.contains("cannot be reached"), "{e}");

        let e = MazeFile::parse("name = \"t\"\ncolour = 3\ngrid = \"\"\"\n###\n\"\"\"\n").unwrap_err();
        assert_eq!(e.line, 2, "{e}");
        assert!(e.message.contains("unknown field"), "{e}");

        let e = MazeFile::parse("name = \"Bad Name\"\ngrid = \"#\"\n").unwrap_err();
        assert!(e.message.contains("lowercase"), "{e}");

        let e = MazeFile::parse("name = \"t\"\nsuccess_radius = -1.0\ngrid = \"\"\"\n####\n#SG#\n####\n\"\"\"\n").unwrap_err();
        assert_eq!(e.line, 2, "{e}");
    }

    #[test]
    fn setting_errors_point_at_the_value_and_values_are_bounded() {
        // A comment that mentions the key comes first; the error points at the value.
        let file = |settings: &str| format!("# name, episode_steps and success_radius below\n{settings}\ngrid = \"\"\"\n####\n#SG#\n####\n\"\"\"\n");
        for (settings, line, column, says) in [
            ("name = \"Bad\"", 2, 8, "lowercase"),
            ("name = \"t\"\nepisode_steps = 0", 3, 17, "between 1 and"),
            ("name = \"t\"\nepisode_steps = 100000000", 3, 17, "between 1 and"),
            ("name = \"t\"\nsuccess_radius = 50.0", 3, 18, "half a cell"),
        ] {
            let e = MazeFile::parse(&file(settings)).unwrap_err();
            assert_eq!((e.line, e.column), (line, column), "{settings}: {e}");
            assert!(e.message.contains(says), "{settings}: {e}");
        }
        assert_eq!(MazeFile::parse(&file("name = \"t\"\nsuccess_radius = 2.0")).unwrap().success_radius, Some(2.0));
        // Grids beyond 200 x 200 cells are refused before any BFS runs.
        let wide = format!("{}\n#S{}G#\n{}\n", "#".repeat(300), ".".repeat(296), "#".repeat(300));
        assert!(maze(&wide).unwrap_err().message.contains("at most 200 x 200"));
    }

    /// Mutated maze files (flipped, inserted, deleted, duplicated and truncated bytes) give an
    /// error or a maze, never a panic; the whole batch within a hang guard.
    #[test]
    fn hostile_maze_files_give_errors_never_panics() {
        let started = std::time::Instant::now();
        let mut sources: Vec<String> = BUILTIN_MAZES.iter().map(|(_, text)| text.to_string()).collect();
        sources.push("name = \"t\"\nepisode_steps = 500\nsuccess_radius = 0.5\neval_goal_in_play_goals = true\ngrid = \"\"\"\n#####\n#S.g#\n#..G#\n#####\n\"\"\"\n".into());
        let (mut errors, mut parsed) = (0, 0);
        for (k, source) in sources.iter().enumerate() {
            for bytes in waymark_base::rng::mutations(source.as_bytes(), 400, k as u64) {
                let text = String::from_utf8_lossy(&bytes).into_owned();
                match std::panic::catch_unwind(|| MazeFile::parse(&text).map(|m| m.grid.diameter())) {
                    Ok(Ok(_)) => parsed += 1,
                    Ok(Err(e)) => {
                        assert!(e.line >= 1 && e.column >= 1 && !e.message.is_empty(), "{e:?}");
                        errors += 1;
                    }
                    Err(_) => panic!("parsing panicked on:\n{text}"),
                }
            }
        }
        assert!(errors > 0 && parsed > 0, "{errors} errors, {parsed} parsed");
        assert!(started.elapsed().as_secs() < 120, "hang guard: {:?}", started.elapsed());
    }

    /// The diameter by one BFS per free cell: what iFUB must equal.
    fn brute_force_diameter(g: &MazeGrid) -> u32 {
        g.free_cells().map(|c| g.distance_map(c).dist.iter().flatten().copied().max().unwrap_or(0)).max().unwrap_or(0)
    }

    #[test]
    fn the_diameter_is_exact_on_built_in_and_random_mazes() {
        for (name, _) in BUILTIN_MAZES {
            let g = builtin_maze(name).unwrap().grid;
            assert_eq!(g.diameter(), brute_force_diameter(&g), "{name}");
        }
        // Random rooms with random walls (the connected ones): open spaces, corridors, cycles.
        let mut rng = waymark_base::rng::rng_from_seed(11);
        let mut tested = 0;
        while tested < 60 {
            use rand::RngExt;
            let (rows, cols) = (rng.random_range(4..14), rng.random_range(4..14));
            let density = rng.random_range(0.0..0.4);
            let mut text = String::new();
            for i in 0..rows {
                for j in 0..cols {
                    let border = i == 0 || j == 0 || i + 1 == rows || j + 1 == cols;
                    text.push(match (i, j) {
                        _ if border => '#',
                        (1, 1) => 'S',
                        _ if (i, j) == (rows - 2, cols - 2) => 'G',
                        _ if rng.random::<f64>() < density => '#',
                        _ => '.',
                    });
                }
                text.push('\n');
            }
            let Ok(g) = MazeGrid::parse(&text, 1, 1) else { continue };
            assert_eq!(g.diameter(), brute_force_diameter(&g), "{text}");
            tested += 1;
        }
        // An open 198 x 198 room: a few BFS, not 39 204 of them.
        let side = 200;
        let mut room = format!("{}\n", "#".repeat(side));
        for i in 1..side - 1 {
            let inner: String = (1..side - 1)
                .map(|j| {
                    if (i, j) == (1, 1) {
                        'S'
                    } else if (i, j) == (side - 2, side - 2) {
                        'G'
                    } else {
                        '.'
                    }
                })
                .collect();
            room += &format!("#{inner}#\n");
        }
        room += &"#".repeat(side);
        assert_eq!(maze(&room).unwrap().grid.diameter(), 2 * (side as u32 - 3));
    }

    #[test]
    fn play_goals_default_to_all_free_cells() {
        let m = maze("#####\n#S.G#\n#####\n").unwrap();
        assert_eq!(m.play_goal_cells(), vec![(1, 1), (1, 2), (1, 3)]);
        assert_eq!(m.episode_steps, 1000);
    }

    #[test]
    fn file_round_trips_through_toml() {
        let m = builtin_maze("large").unwrap();
        let text = toml::to_string(&m).unwrap();
        assert_eq!(MazeFile::parse(&text).unwrap(), m);
    }
}
