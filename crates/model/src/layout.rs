//! What a plant's states, sensors and inputs are called.
//!
//! Everything past the estimators — Parquet columns, table labels, recording
//! entity paths, χ² degrees of freedom — is derived from a [`Layout`], so the
//! runner, the tables and the recordings never name a plant's states. The column
//! rules are documented in `data/README.md`.

/// One state component.
#[derive(Debug, Clone, PartialEq)]
pub struct StateDef {
    /// Identifier used in column names (`theta` → `theta_true`, `rmse_theta`).
    pub name: &'static str,
    /// Symbol for tables and plots (`θ`).
    pub symbol: &'static str,
    /// Unit (`rad`, `m/s`).
    pub unit: &'static str,
    /// What it is, in words (`angle`, `velocity`), for the verdict.
    pub quantity: &'static str,
    /// The state that is this one's time derivative, if it is in the state
    /// (`theta` → `omega`): what naive differencing estimates from readings.
    pub rate: Option<usize>,
}

/// One measurement component (a scalar sensor).
#[derive(Debug, Clone, PartialEq)]
pub struct SensorDef {
    /// Identifier (`theta`, `pos`); the column is `z_<name>` unless overridden.
    pub name: &'static str,
    /// The state it measures directly (plus noise) where [`direct`](Self::direct);
    /// otherwise the state it is shown with.
    pub state: usize,
    /// Whether the reading is `x[state]` plus noise. A model file's sensor
    /// that measures an expression (a range, a bearing) is not: naive
    /// differencing, a replay's first-reading prior and the recordings'
    /// overlay of readings on states skip it.
    pub direct: bool,
    /// Unit of a reading.
    pub unit: &'static str,
}

/// One input component.
#[derive(Debug, Clone, PartialEq)]
pub struct InputDef {
    /// Identifier (`torque`, `force`): the metric `rms_<name>`.
    pub name: &'static str,
    /// Unit (`N·m`, `N`).
    pub unit: &'static str,
}

/// The state layout of a plant: names, units, sensors, inputs and the states the
/// questions are about.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// The plant's kind (`pendulum`, `cart-pole`).
    pub plant: &'static str,
    /// The states, in state-vector order.
    pub states: Vec<StateDef>,
    /// The measurement components, in measurement-vector order.
    pub sensors: Vec<SensorDef>,
    /// The inputs.
    pub inputs: Vec<InputDef>,
    /// The unmeasured rate the experiment is about (peak error, recovery time).
    pub focus: usize,
    /// The state whose magnitude the failure rule and the settling time watch.
    pub upright: usize,
    /// Column names of the covariance entries, overriding `cov_<a>_<b>`
    /// (the pendulum keeps its historical `p_tt, p_to, p_oo`).
    pub cov_names: Option<Vec<&'static str>>,
    /// Column names of the readings, overriding `z_<sensor>` (the pendulum: `z`).
    pub z_names: Option<Vec<&'static str>>,
    /// Keep only the covariance entries inside consecutive blocks of this many
    /// states (the chain: 2, each pendulum's `θ, ω` block), instead of the whole
    /// upper triangle, which grows as n²/2.
    pub cov_block: Option<usize>,
    /// The states the Markdown tables and the recordings' time series show, in
    /// order; `None`: all of them. Parquet files always have every state.
    pub shown: Option<Vec<usize>>,
    /// The two states the recordings' phase view plots (→, ↓); `None`:
    /// `(upright, focus)`.
    pub phase: Option<(usize, usize)>,
    /// Name several inputs' columns `u_<input>`, `u_cmd_<input>` (a model
    /// file's) instead of by index `u_<i>` (the chain's).
    pub inputs_by_name: bool,
}

impl Layout {
    /// The phase view's states: [`phase`](Self::phase), else `(upright, focus)`.
    pub fn phase_states(&self) -> (usize, usize) {
        self.phase.unwrap_or((self.upright, self.focus))
    }

    /// `N`.
    pub fn n(&self) -> usize {
        self.states.len()
    }

    /// `M`.
    pub fn m(&self) -> usize {
        self.sensors.len()
    }

    /// `<s>_true` per state.
    pub fn truth_columns(&self) -> Vec<String> {
        self.states
            .iter()
            .map(|s| format!("{}_true", s.name))
            .collect()
    }

    /// `<s>_hat` per state.
    pub fn estimate_columns(&self) -> Vec<String> {
        self.states
            .iter()
            .map(|s| format!("{}_hat", s.name))
            .collect()
    }

    /// The covariance entries kept, `(a, b)` with `a ≤ b` in layout order
    /// (row-major upper triangle, or of each block with [`cov_block`](Self::cov_block)).
    pub fn cov_entries(&self) -> Vec<(usize, usize)> {
        self.cov_entries_iter().collect()
    }

    fn cov_entries_iter(&self) -> impl Iterator<Item = (usize, usize)> {
        let n = self.n();
        let block = self.cov_block.unwrap_or(n).max(1);
        (0..n)
            .flat_map(move |a| (a..n).map(move |b| (a, b)))
            .filter(move |(a, b)| a / block == b / block)
    }

    /// The inputs the recordings show: all of them, or with
    /// [`shown`](Self::shown) set, the first and the last.
    pub fn shown_inputs(&self) -> Vec<usize> {
        let k = self.inputs.len();
        match (&self.shown, k) {
            (None, _) | (Some(_), 0..=2) => (0..k).collect(),
            (Some(_), _) => vec![0, k - 1],
        }
    }

    /// The states tables and recordings show ([`shown`](Self::shown)).
    pub fn shown_states(&self) -> Vec<usize> {
        self.shown
            .clone()
            .unwrap_or_else(|| (0..self.n()).collect())
    }

    /// `cov_<a>_<b>` per entry of [`cov_entries`](Self::cov_entries).
    pub fn cov_columns(&self) -> Vec<String> {
        match &self.cov_names {
            Some(v) => v.iter().map(|s| s.to_string()).collect(),
            None => self
                .cov_entries()
                .into_iter()
                .map(|(a, b)| format!("cov_{}_{}", self.states[a].name, self.states[b].name))
                .collect(),
        }
    }

    /// Index into [`cov_entries`](Self::cov_entries) of the variance of state `i`.
    pub fn variance_entry(&self, i: usize) -> usize {
        self.cov_entry(i, i).unwrap_or(0)
    }

    /// Index into [`cov_entries`](Self::cov_entries) of `P[a, b]`, if it is kept.
    pub fn cov_entry(&self, a: usize, b: usize) -> Option<usize> {
        let key = (a.min(b), a.max(b));
        self.cov_entries_iter().position(|e| e == key)
    }

    /// `z_<sensor>` per measurement component.
    pub fn z_columns(&self) -> Vec<String> {
        match &self.z_names {
            Some(v) => v.iter().map(|s| s.to_string()).collect(),
            None => self
                .sensors
                .iter()
                .map(|s| format!("z_{}", s.name))
                .collect(),
        }
    }

    /// Commanded and applied input columns: `u_cmd`, `u` for one input;
    /// `u_cmd_<i>`, `u_<i>` for several (`u_cmd_<input>`, `u_<input>` with
    /// [`inputs_by_name`](Self::inputs_by_name)).
    pub fn input_columns(&self) -> (Vec<String>, Vec<String>) {
        if self.inputs.len() == 1 {
            (vec!["u_cmd".into()], vec!["u".into()])
        } else if self.inputs_by_name {
            self.inputs
                .iter()
                .map(|i| (format!("u_cmd_{}", i.name), format!("u_{}", i.name)))
                .unzip()
        } else {
            (0..self.inputs.len())
                .map(|i| (format!("u_cmd_{i}"), format!("u_{i}")))
                .unzip()
        }
    }

    /// The index of the state called `name`.
    pub fn state_index(&self, name: &str) -> Option<usize> {
        self.states.iter().position(|s| s.name == name)
    }

    /// The state names, comma-separated (for error messages).
    pub fn state_names(&self) -> String {
        self.states
            .iter()
            .map(|s| s.name)
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// For each sensor that measures a state with a rate in the state: `(sensor,
    /// state, rate state)` — the pairs naive differencing works on.
    pub fn rate_pairs(&self) -> Vec<(usize, usize, usize)> {
        self.sensors
            .iter()
            .enumerate()
            .filter(|(_, s)| s.direct)
            .filter_map(|(j, s)| self.states[s.state].rate.map(|r| (j, s.state, r)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn four() -> Layout {
        let st = |name, rate| StateDef {
            name,
            symbol: name,
            unit: "",
            quantity: name,
            rate,
        };
        Layout {
            plant: "test",
            states: vec![
                st("a", Some(1)),
                st("b", None),
                st("c", Some(3)),
                st("d", None),
            ],
            sensors: vec![
                SensorDef {
                    name: "a",
                    state: 0,
                    direct: true,
                    unit: "",
                },
                SensorDef {
                    name: "c",
                    state: 2,
                    direct: true,
                    unit: "",
                },
            ],
            inputs: vec![InputDef {
                name: "force",
                unit: "N",
            }],
            focus: 3,
            upright: 2,
            cov_names: None,
            z_names: None,
            cov_block: None,
            shown: None,
            phase: None,
            inputs_by_name: false,
        }
    }

    #[test]
    fn columns_follow_the_naming_rule() {
        let l = four();
        assert_eq!(l.truth_columns(), ["a_true", "b_true", "c_true", "d_true"]);
        assert_eq!(l.z_columns(), ["z_a", "z_c"]);
        let cov = l.cov_columns();
        assert_eq!(cov.len(), 10);
        assert_eq!(cov[0], "cov_a_a");
        assert_eq!(cov[1], "cov_a_b");
        assert_eq!(cov[4], "cov_b_b");
        assert_eq!(cov[9], "cov_d_d");
        for i in 0..4 {
            assert_eq!(l.cov_entries()[l.variance_entry(i)], (i, i));
        }
        assert_eq!(l.rate_pairs(), [(0, 0, 1), (1, 2, 3)]);
        assert_eq!(l.input_columns().0, ["u_cmd"]);
        assert_eq!(l.shown_states(), [0, 1, 2, 3]);
    }

    #[test]
    fn cov_blocks_keep_each_blocks_upper_triangle() {
        let l = Layout {
            cov_block: Some(2),
            ..four()
        };
        assert_eq!(
            l.cov_entries(),
            [(0, 0), (0, 1), (1, 1), (2, 2), (2, 3), (3, 3)]
        );
        assert_eq!(
            l.cov_columns(),
            [
                "cov_a_a", "cov_a_b", "cov_b_b", "cov_c_c", "cov_c_d", "cov_d_d"
            ]
        );
        for i in 0..4 {
            assert_eq!(l.cov_entries()[l.variance_entry(i)], (i, i));
        }
        assert_eq!(l.cov_entry(3, 2), Some(4));
        assert_eq!(l.cov_entry(1, 2), None);
    }
}
