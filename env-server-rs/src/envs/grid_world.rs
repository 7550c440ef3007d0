//! RobotGridWorld-v0, a port of env-server/env_server/tasks/grid_world.py:
//! the same layouts, dynamics, observations, frames and exact Q*.

use std::collections::{HashMap, HashSet};

use serde_json::{json, Value as Json};

use super::{discrete_action, f32_box, f32_value, kwarg, native};
use crate::env::{Env, EnvError, Transition};
use crate::kwargs::Kwargs;
use crate::registry::EnvEntry;
use crate::EnvRng;
use protocol::types::{Info, KwargType, QStar, Source};
use protocol::Space;
use protocol::Tensor;
use protocol::Value;

const ACTIONS: [&str; 4] = ["up", "down", "left", "right"];
const MOVES: [(i64, i64); 4] = [(-1, 0), (1, 0), (0, -1), (0, 1)];
const CELL_PX: usize = 16;
// wall, free, goal, robot
const PALETTE: [[u8; 3]; 4] = [[60, 60, 60], [255, 255, 255], [0, 190, 0], [30, 60, 230]];

fn default_walls() -> Vec<[i64; 2]> {
    (0..7)
        .map(|r| [r, 3])
        .chain((3..10).map(|r| [r, 6]))
        .collect()
}

pub(super) fn entry() -> EnvEntry {
    let walls: Vec<Json> = default_walls().iter().map(|w| json!(w)).collect();
    let entry = EnvEntry::new("RobotGridWorld-v0", |kwargs| {
        GridWorld::from_kwargs(kwargs).map(|g| Box::new(g) as Box<dyn Env>)
    })
    .source(Source::Other("rust".into()))
    .kwarg(
        "rows",
        kwarg(
            KwargType::Int,
            10.into(),
            "grid rows",
            Some(1.0),
            Some(50.0),
        ),
    )
    .kwarg(
        "cols",
        kwarg(
            KwargType::Int,
            10.into(),
            "grid columns",
            Some(1.0),
            Some(50.0),
        ),
    )
    .kwarg(
        "walls",
        kwarg(
            KwargType::Cells,
            Json::Array(walls),
            "wall cells [row, col] (the default is for the 10 x 10 grid)",
            Some(0.0),
            Some(49.0),
        ),
    )
    .kwarg(
        "start",
        kwarg(
            KwargType::IntList,
            json!([0, 0]),
            "start cell [row, col], or [] for a random free cell each reset",
            Some(0.0),
            Some(49.0),
        ),
    )
    .kwarg(
        "goal",
        kwarg(
            KwargType::IntList,
            json!([9, 9]),
            "goal cell [row, col]",
            Some(0.0),
            Some(49.0),
        ),
    )
    .kwarg(
        "slip",
        kwarg(
            KwargType::Float,
            0.0.into(),
            "probability that one of the other three actions is taken instead",
            Some(0.0),
            Some(0.99),
        ),
    )
    .kwarg(
        "max_episode_steps",
        kwarg(
            KwargType::Int,
            100.into(),
            "time limit in steps (then truncated)",
            Some(1.0),
            Some(100_000.0),
        ),
    )
    .reward_range(0.0, 1.0)
    .renders()
    .render_fps(4.0) // the Python task's metadata
    .q_star();
    native(
        entry,
        "Grid navigation (paper III-A): Discrete(4) up/down/left/right, observation normalised \
         [row, col], reward 1 on entering the goal (terminal) else 0, exact Q* by value iteration",
    )
}

pub struct GridWorld {
    rows: i64,
    cols: i64,
    slip: f64,
    /// Free cells in row-major order; a state is an index into this list.
    cells: Vec<[i64; 2]>,
    next_index: Vec<[usize; 4]>,
    observations: Vec<[f32; 2]>,
    goal: [i64; 2],
    goal_index: usize,
    /// `None`: a uniformly random free non-goal cell each reset.
    start_index: Option<usize>,
    state: Option<usize>,
    rng: EnvRng,
}

fn cells_of(kwargs: &Kwargs, name: &str) -> Result<Vec<Vec<i64>>, String> {
    let list = kwargs
        .get(name)
        .and_then(Json::as_array)
        .ok_or(format!("{name} is no list"))?;
    list.iter()
        .map(|c| match c {
            Json::Array(xs) => xs
                .iter()
                .map(|x| x.as_i64().ok_or(format!("{name}: {x} is no int")))
                .collect(),
            x => x
                .as_i64()
                .map(|x| vec![x])
                .ok_or(format!("{name}: {x} is no int")),
        })
        .collect()
}

impl GridWorld {
    fn from_kwargs(kwargs: &Kwargs) -> Result<Self, String> {
        let int = |name: &str| {
            kwargs
                .get(name)
                .and_then(Json::as_i64)
                .ok_or(format!("{name} is no int"))
        };
        let walls = cells_of(kwargs, "walls")?;
        let flat =
            |name: &str| -> Result<Vec<i64>, String> { Ok(cells_of(kwargs, name)?.concat()) };
        let slip = kwargs
            .get("slip")
            .and_then(Json::as_f64)
            .ok_or("slip is no float")?;
        GridWorld::new(
            int("rows")?,
            int("cols")?,
            &walls,
            &flat("start")?,
            &flat("goal")?,
            slip,
        )
    }

    /// The Python env's checks, with its messages (ValueError there, `invalid_kwargs` here).
    pub fn new(
        rows: i64,
        cols: i64,
        walls: &[Vec<i64>],
        start: &[i64],
        goal: &[i64],
        slip: f64,
    ) -> Result<Self, String> {
        if rows < 1 || cols < 1 {
            return Err(format!("rows and cols must be >= 1, got {rows} x {cols}"));
        }
        if !(0.0..1.0).contains(&slip) {
            return Err(format!("slip must be in [0, 1), got {slip}"));
        }
        let cell = |name: &str, c: &[i64]| -> Result<[i64; 2], String> {
            if c.len() != 2 || !(0..rows).contains(&c[0]) || !(0..cols).contains(&c[1]) {
                return Err(format!(
                    "{name}: {c:?} is not a [row, col] cell of the {rows} x {cols} grid \
                     (pass walls, start and goal when changing rows or cols)"
                ));
            }
            Ok([c[0], c[1]])
        };
        let walls: HashSet<[i64; 2]> = walls
            .iter()
            .map(|w| cell("walls", w))
            .collect::<Result<_, _>>()?;
        let goal = cell("goal", goal)?;
        if walls.contains(&goal) {
            return Err(format!("goal {goal:?} is a wall"));
        }
        let cells: Vec<[i64; 2]> = (0..rows)
            .flat_map(|r| (0..cols).map(move |c| [r, c]))
            .filter(|c| !walls.contains(c))
            .collect();
        let index: HashMap<[i64; 2], usize> =
            cells.iter().enumerate().map(|(i, c)| (*c, i)).collect();
        let next_index = cells
            .iter()
            .map(|&[r, c]| {
                MOVES.map(|(dr, dc)| *index.get(&[r + dr, c + dc]).unwrap_or(&index[&[r, c]]))
            })
            .collect();
        let (dr, dc) = ((rows - 1).max(1) as f64, (cols - 1).max(1) as f64);
        let observations = cells
            .iter()
            .map(|&[r, c]| [(r as f64 / dr) as f32, (c as f64 / dc) as f32])
            .collect();
        let start_index = if start.is_empty() {
            if cells.len() < 2 {
                return Err("a random start needs a free cell besides the goal".into());
            }
            None
        } else {
            let start = cell("start", start)?;
            match index.get(&start) {
                Some(&i) if start != goal => Some(i),
                _ => {
                    return Err(format!(
                        "start {start:?} must be a free cell other than the goal"
                    ))
                }
            }
        };
        Ok(GridWorld {
            rows,
            cols,
            slip,
            goal_index: index[&goal],
            goal,
            cells,
            next_index,
            observations,
            start_index,
            state: None,
            rng: EnvRng::new(),
        })
    }

    fn info(&self, state: usize) -> Info {
        let mut info = Info::new();
        info.insert("cell".into(), json!(self.cells[state]));
        info
    }

    /// Exact Q* by value iteration (tolerance 1e-10); the goal is terminal, so its Q is 0.
    pub fn q_values(&self, gamma: f64) -> Vec<[f64; 4]> {
        let s = self.cells.len();
        let reward: Vec<[f64; 4]> = self
            .next_index
            .iter()
            .map(|n| n.map(|j| (j == self.goal_index) as u8 as f64))
            .collect();
        // mix[a][b] = P(action b is taken | a chosen)
        let mix: [[f64; 4]; 4] = std::array::from_fn(|a| {
            std::array::from_fn(|b| {
                if a == b {
                    1.0 - self.slip
                } else {
                    self.slip / 3.0
                }
            })
        });
        let mut q = vec![[0.0; 4]; s];
        loop {
            let mut v: Vec<f64> = q
                .iter()
                .map(|row| row.iter().copied().fold(f64::NEG_INFINITY, f64::max))
                .collect();
            v[self.goal_index] = 0.0;
            let mut new = vec![[0.0; 4]; s];
            let mut change: f64 = 0.0;
            for i in 0..s {
                if i != self.goal_index {
                    let backup: [f64; 4] =
                        std::array::from_fn(|b| reward[i][b] + gamma * v[self.next_index[i][b]]);
                    new[i] = std::array::from_fn(|a| (0..4).map(|b| backup[b] * mix[a][b]).sum());
                }
                for a in 0..4 {
                    change = change.max((new[i][a] - q[i][a]).abs());
                }
            }
            q = new;
            if change < 1e-10 {
                return q;
            }
        }
    }
}

impl Env for GridWorld {
    fn observation_space(&self) -> Space {
        f32_box(&[0.0, 0.0], &[1.0, 1.0])
    }

    fn action_space(&self) -> Space {
        Space::Discrete { n: 4, start: 0 }
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        _options: Option<&Json>,
    ) -> Result<(Value, Info), EnvError> {
        self.rng.reseed(seed);
        let state = match self.start_index {
            Some(i) => i,
            None => {
                // A uniform free cell other than the goal.
                let k = self.rng.below(self.cells.len() as u64 - 1) as usize;
                if k >= self.goal_index {
                    k + 1
                } else {
                    k
                }
            }
        };
        self.state = Some(state);
        Ok((f32_value(&self.observations[state]), self.info(state)))
    }

    fn step(&mut self, action: &Value) -> Result<Transition, EnvError> {
        let state = self
            .state
            .ok_or_else(|| EnvError::Failed("reset before stepping".into()))?;
        let mut action = discrete_action(action)? as usize;
        if self.slip > 0.0 && self.rng.uniform(0.0, 1.0) < self.slip {
            action = (action + 1 + self.rng.below(3) as usize) % 4;
        }
        let next = self.next_index[state][action];
        self.state = Some(next);
        let at_goal = next == self.goal_index;
        Ok(Transition {
            observation: f32_value(&self.observations[next]),
            reward: at_goal as u8 as f64,
            terminated: at_goal,
            truncated: false,
            info: self.info(next),
        })
    }

    fn render(&mut self) -> Result<Tensor, EnvError> {
        let (rows, cols) = (self.rows as usize, self.cols as usize);
        let mut kinds = vec![0usize; rows * cols];
        for &[r, c] in &self.cells {
            kinds[r as usize * cols + c as usize] = 1;
        }
        kinds[self.goal[0] as usize * cols + self.goal[1] as usize] = 2;
        if let Some(s) = self.state {
            let [r, c] = self.cells[s];
            kinds[r as usize * cols + c as usize] = 3;
        }
        let (height, width) = (rows * CELL_PX, cols * CELL_PX);
        let mut pixels = Vec::with_capacity(height * width * 3);
        for y in 0..height {
            for x in 0..width {
                pixels.extend_from_slice(&PALETTE[kinds[(y / CELL_PX) * cols + x / CELL_PX]]);
            }
        }
        Tensor::new(protocol::DType::Uint8, vec![height, width, 3], pixels)
            .map_err(|e| EnvError::Failed(e.to_string()))
    }

    fn q_star(&self, gamma: f64) -> Result<QStar, EnvError> {
        if !(0.0..1.0).contains(&gamma) {
            return Err(EnvError::Failed(format!(
                "gamma must be in [0, 1), got {gamma}"
            )));
        }
        let s = self.cells.len();
        let tensor = |t: protocol::Result<Tensor>| t.map_err(|e| EnvError::Failed(e.to_string()));
        let q: Vec<f64> = self.q_values(gamma).concat();
        let observations: Vec<f32> = self.observations.concat();
        let cells: Vec<i64> = self.cells.concat();
        Ok(QStar {
            gamma,
            actions: ACTIONS.map(str::to_owned).to_vec(),
            observations: tensor(Tensor::from_slice(&[s, 2], &observations))?,
            q: tensor(Tensor::from_slice(&[s, 4], &q))?,
            cells: tensor(Tensor::from_slice(&[s, 2], &cells))?,
            terminal: (0..s).map(|i| i == self.goal_index).collect(),
        })
    }
}
