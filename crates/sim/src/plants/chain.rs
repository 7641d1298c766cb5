//! The chain of coupled inverted pendulums (`docs/plants/chain.md`): the plant
//! of the scaling experiments (`chain-20`, `chain-64`).
//!
//! YAML (every field optional; defaults in brackets):
//!
//! ```yaml
//! plant: { kind: chain, pendulums: 10,     # 10 (20 states) or 32 (64 states)
//!          coupling: 2.0,                  # spring stiffness k (1/s²)
//!          g: 9.81, length: 1.0, mass: 1.0, damping: 0.1,
//!          substeps: 10, filter_model: euler, filter_substeps: 1 }
//! noise: { q: 0.05, sigma_z: 0.06 }        # per pendulum, as for the pendulum
//! controller: { kp: 30, kd: 8, torque_limit: 15 }   # one PD motor per pendulum
//! ```
//!
//! Every pendulum has its own motor, `u_i = clip(−kp·θ̂_i − kd·ω̂_i, ±torque_limit)`,
//! and its own angle sensor. The state sizes are compile-time constants (the
//! runner and the nalgebra filters are generic over them), so the chain lengths
//! on offer are a list: [`SIZES`].

use super::{Plant, Truth, pairwise_q};
use crate::problems::Validator;
use estlab_model::layout::{InputDef, SensorDef, StateDef};
use estlab_model::{ChainOde, Discretisation, Discretised, Layout, PendulumParams};
use nalgebra::{SMatrix, SVector};
use serde::Deserialize;
use std::sync::{LazyLock, Mutex};

// This module's rows of the plant table (`plant_table!`, gathered by
// crates/sim/build.rs): its plants. Another size needs a row here, a line in
// `SIZES`, a `chain_plant!` line and an arm in `ChainPlant::from_sections`.
plant_table_rows! {
    Chain10(ChainPlant<10>; 20, 10, 10; chain10; "chain"; "The chain of 10 pendulums (20 states)."),
    Chain32(ChainPlant<32>; 64, 32, 32; chain32; ""; "The chain of 32 pendulums (64 states)."),
}

/// The chain lengths (pendulums) an experiment may ask for.
pub const SIZES: [usize; 2] = [10, 32];

/// The filters' model of a chain of `M` pendulums (`N = 2M` states).
pub type ChainModel<const M: usize> = Discretised<ChainOde, M>;

/// `plant:` for the chain.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantCfg {
    /// `chain`.
    pub kind: String,
    /// The number of pendulums, one of [`SIZES`].
    pub pendulums: usize,
    /// Spring stiffness between neighbours, k (1/s²).
    pub coupling: f64,
    /// g (m/s²).
    pub g: f64,
    /// L (m).
    pub length: f64,
    /// m (kg).
    pub mass: f64,
    /// b (1/s).
    pub damping: f64,
    /// RK4 substeps per filter step for the truth.
    pub substeps: u32,
    /// `euler` or `rk4`.
    pub filter_model: String,
    /// RK4 substeps of the filters' model.
    pub filter_substeps: u32,
}

impl Default for PlantCfg {
    fn default() -> Self {
        let p = PendulumParams::default();
        Self {
            kind: "chain".into(),
            pendulums: 10,
            coupling: 2.0,
            g: p.g,
            length: p.length,
            mass: p.mass,
            damping: p.damping,
            substeps: 10,
            filter_model: "euler".into(),
            filter_substeps: 1,
        }
    }
}

/// `model_mismatch:` for the chain: the truth's values.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct MismatchCfg {
    /// True k (1/s²).
    pub coupling: Option<f64>,
    /// True b (1/s).
    pub damping: Option<f64>,
}

/// The checked chain of `M` pendulums.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainPlant<const M: usize> {
    /// What the filters believe (and the nominal truth).
    pub ode: ChainOde,
    /// Filter step (s).
    pub dt: f64,
    /// The filters' discretisation.
    pub scheme: Discretisation,
    /// RK4 substeps of the truth.
    pub substeps: u32,
    /// Spectral density of each pendulum's process noise (rad²/s³).
    pub q: f64,
    /// Sensor σ (rad), the same for every angle.
    pub sigma_z: f64,
    /// Proportional gain (N·m/rad).
    pub kp: f64,
    /// Derivative gain (N·m·s/rad).
    pub kd: f64,
    /// Torque limit (N·m).
    pub torque_limit: f64,
    /// Its layout ([`layout`]`(M)`), kept so that asking for it takes no lock.
    pub layout: &'static Layout,
}

/// The checked sections, before the size is known to the type system.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainSpec {
    /// The number of pendulums (one of [`SIZES`] once checked).
    pub pendulums: usize,
    /// The plant's values (the size aside).
    pub ode: ChainOde,
    dt: f64,
    scheme: Discretisation,
    substeps: u32,
    q: f64,
    sigma_z: f64,
    kp: f64,
    kd: f64,
    torque_limit: f64,
}

impl ChainSpec {
    /// Checks the chain's sections (the pendulum's `noise` and `controller`).
    pub(crate) fn check(
        v: &mut Validator<'_>,
        plant: &PlantCfg,
        noise: &super::pendulum::NoiseCfg,
        ctl: &super::pendulum::ControllerCfg,
        dt: f64,
    ) -> Self {
        if !SIZES.contains(&plant.pendulums) {
            v.problem(
                "plant.pendulums",
                format!(
                    "{} is not on offer: the chain has {} pendulums ({} states); its size is a compile-time constant, so another one needs a line in `SIZES`, a row in its `plant_table_rows!` block, a `chain_plant!` line and an arm in `ChainPlant::from_sections` (crates/sim/src/plants/chain.rs)",
                    plant.pendulums,
                    SIZES.map(|s| s.to_string()).join(" or "),
                    SIZES.map(|s| (2 * s).to_string()).join(" or "),
                ),
            );
        }
        v.non_negative("plant.coupling", plant.coupling, " 1/s²");
        v.positive("plant.g", plant.g, " m/s²");
        v.positive("plant.length", plant.length, " m");
        v.positive("plant.mass", plant.mass, " kg");
        v.non_negative("plant.damping", plant.damping, " 1/s");
        let scheme = super::integration(
            v,
            plant.substeps,
            &plant.filter_model,
            plant.filter_substeps,
        );
        v.non_negative("noise.q", noise.q, " rad²/s³");
        v.positive("noise.sigma_z", noise.sigma_z, " rad");
        v.finite("controller.kp", ctl.kp);
        v.finite("controller.kd", ctl.kd);
        v.positive("controller.torque_limit", ctl.torque_limit, " N·m");
        Self {
            pendulums: plant.pendulums,
            ode: ChainOde {
                params: PendulumParams {
                    g: plant.g,
                    length: plant.length,
                    mass: plant.mass,
                    damping: plant.damping,
                },
                coupling: plant.coupling,
            },
            dt,
            scheme,
            substeps: plant.substeps,
            q: noise.q,
            sigma_z: noise.sigma_z,
            kp: ctl.kp,
            kd: ctl.kd,
            torque_limit: ctl.torque_limit,
        }
    }

    /// The plant with its size `M` (which must be `pendulums`).
    pub(crate) fn sized<const M: usize>(&self) -> ChainPlant<M> {
        ChainPlant {
            ode: self.ode,
            dt: self.dt,
            scheme: self.scheme,
            substeps: self.substeps,
            q: self.q,
            sigma_z: self.sigma_z,
            kp: self.kp,
            kd: self.kd,
            torque_limit: self.torque_limit,
            layout: layout(M),
        }
    }
}

/// The layout of a chain of `pendulums`: `theta_0, omega_0, theta_1, …`; a
/// sensor `theta_i` and a motor `torque_i` per pendulum; tables and recordings
/// show the first and the last pendulum. Built once per size (its names are
/// leaked once, which `Layout`'s `&'static str` asks for), when a chain is
/// checked; the plant keeps it.
pub fn layout(pendulums: usize) -> &'static Layout {
    static LAYOUTS: LazyLock<Mutex<Vec<(usize, &'static Layout)>>> =
        LazyLock::new(|| Mutex::new(Vec::new()));
    let mut known = LAYOUTS.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, l)) = known.iter().find(|(p, _)| *p == pendulums) {
        return l;
    }
    let leak = |s: String| -> &'static str { Box::leak(s.into_boxed_str()) };
    let mut states = Vec::new();
    for i in 0..pendulums {
        states.push(StateDef {
            name: leak(format!("theta_{i}")),
            symbol: leak(format!("θ{}", subscript(i))),
            unit: "rad",
            quantity: leak(format!("angle of pendulum {i}")),
            rate: Some(2 * i + 1),
        });
        states.push(StateDef {
            name: leak(format!("omega_{i}")),
            symbol: leak(format!("ω{}", subscript(i))),
            unit: "rad/s",
            quantity: leak(format!("velocity of pendulum {i}")),
            rate: None,
        });
    }
    let last = pendulums.saturating_sub(1);
    let l: &'static Layout = Box::leak(Box::new(Layout {
        plant: "chain",
        sensors: (0..pendulums)
            .map(|i| SensorDef {
                name: states[2 * i].name,
                state: 2 * i,
                direct: true,
                unit: "rad",
            })
            .collect(),
        inputs: (0..pendulums)
            .map(|i| InputDef {
                name: leak(format!("torque_{i}")),
                unit: "N·m",
            })
            .collect(),
        states,
        focus: 1,
        upright: 0,
        cov_names: None,
        z_names: None,
        cov_block: Some(2),
        shown: Some(if last > 0 {
            vec![0, 1, 2 * last, 2 * last + 1]
        } else {
            vec![0, 1]
        }),
        phase: None,
        inputs_by_name: false,
    }));
    known.push((pendulums, l));
    l
}

/// `i` in Unicode subscript digits.
fn subscript(i: usize) -> String {
    i.to_string()
        .chars()
        .map(|c| char::from_u32(0x2080 + c.to_digit(10).unwrap_or(0)).unwrap_or(c))
        .collect()
}

impl<const M: usize> ChainPlant<M> {
    /// The truth of a `model_mismatch` event.
    pub(crate) fn mismatch(
        &self,
        v: &mut Validator<'_>,
        path: &str,
        m: &MismatchCfg,
        truth: &mut Truth,
    ) {
        let Truth::Chain(t) = truth else {
            v.problem(path, truth.mismatched("chain"));
            return;
        };
        if let Some(x) = m.coupling {
            v.non_negative(&format!("{path}.coupling"), x, " 1/s²");
            t.coupling = x;
        }
        if let Some(x) = m.damping {
            v.non_negative(&format!("{path}.damping"), x, " 1/s");
            t.params.damping = x;
        }
    }

    /// The pendulums side by side, pivots 1.5·L apart, each drawn upright.
    pub fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>> {
        let l = self.ode.params.length;
        (0..M)
            .map(|i| {
                let pivot = 1.5 * l * i as f64;
                let theta = x.get(2 * i).copied().unwrap_or(0.0);
                vec![
                    [pivot as f32, 0.0],
                    [(pivot + l * theta.sin()) as f32, (l * theta.cos()) as f32],
                ]
            })
            .collect()
    }

    /// The ground under the row of pivots.
    pub fn scenery(&self) -> Vec<Vec<[f32; 2]>> {
        let l = self.ode.params.length as f32;
        let end = 1.5 * l * (M.max(1) - 1) as f32;
        vec![vec![[-1.3 * l, -0.3 * l], [end + 1.3 * l, -0.3 * l]]]
    }

    /// One line for the summary.
    pub fn describe(&self) -> String {
        let p = &self.ode.params;
        format!(
            "chain of {M} coupled inverted pendulums ({} states; k = {} 1/s², g = {} m/s², L = {} m, m = {} kg, b = {} 1/s; a PD motor each), filters' model: {}",
            2 * M,
            self.ode.coupling,
            p.g,
            p.length,
            p.mass,
            p.damping,
            self.scheme
        )
    }
}

macro_rules! chain_plant {
    ($m:literal, $n:literal) => {
        impl Plant<$n, $m, $m> for ChainPlant<$m> {
            type Model = ChainModel<$m>;
            type Truth = ChainOde;

            fn layout(&self) -> &'static Layout {
                self.layout
            }

            fn model(&self) -> ChainModel<$m> {
                Discretised::new(
                    self.ode,
                    self.dt,
                    self.scheme,
                    std::array::from_fn(|i| 2 * i),
                )
            }

            fn truth(&self, truth: &Truth) -> Result<ChainOde, String> {
                match *truth {
                    Truth::Chain(t) => Ok(t),
                    _ => Err(truth.mismatched("chain")),
                }
            }

            fn truth_substeps(&self) -> u32 {
                self.substeps
            }

            fn q_true(&self) -> SMatrix<f64, $n, $n> {
                let pairs: Vec<(usize, usize, f64)> =
                    (0..$m).map(|i| (2 * i, 2 * i + 1, self.q)).collect();
                pairwise_q(&pairs, self.dt)
            }

            fn r(&self) -> SMatrix<f64, $m, $m> {
                SMatrix::<f64, $m, $m>::identity() * (self.sigma_z * self.sigma_z)
            }

            #[inline]
            fn control(&self, xh: &SVector<f64, $n>, _t: f64) -> SVector<f64, $m> {
                SVector::<f64, $m>::from_fn(|i, _| -self.kp * xh[2 * i] - self.kd * xh[2 * i + 1])
            }

            fn limits(&self) -> SVector<f64, $m> {
                SVector::<f64, $m>::from_element(self.torque_limit)
            }

            fn failure(&self, x: &SVector<f64, $n>) -> Option<String> {
                (0..$m)
                    .find(|i| x[2 * i].abs() > std::f64::consts::FRAC_PI_2)
                    .map(|i| {
                        format!(
                            "pendulum {i} of the chain fell: |θ{}| = {:.3} rad > π/2",
                            subscript(i),
                            x[2 * i].abs()
                        )
                    })
            }
        }
    };
}

chain_plant!(10, 20);
chain_plant!(32, 64);

impl<const M: usize> super::PlantDef for ChainPlant<M> {
    fn from_sections(
        v: &mut Validator<'_>,
        f: &crate::config::ExperimentFile,
        dt: f64,
    ) -> super::PlantSpec {
        let (p, n, c): (
            PlantCfg,
            super::pendulum::NoiseCfg,
            super::pendulum::ControllerCfg,
        ) = super::sections(v, f);
        let spec = ChainSpec::check(v, &p, &n, &c, dt);
        match spec.pendulums {
            10 => super::PlantSpec::Chain10(spec.sized()),
            32 => super::PlantSpec::Chain32(spec.sized()),
            n => {
                // A size not in `SIZES` is reported by `check`; one that is
                // but has no arm here must not run as another size.
                if SIZES.contains(&n) {
                    v.problem(
                        "plant.pendulums",
                        format!("{n} is in `chain::SIZES` but has no arm in `ChainPlant::from_sections` (crates/sim/src/plants/chain.rs): an estlab bug, please report it"),
                    );
                }
                super::PlantSpec::Chain10(spec.sized())
            }
        }
    }
    fn layout_of(&self) -> &'static Layout {
        self.layout
    }
    fn limits_of(&self) -> Vec<f64> {
        vec![self.torque_limit; M]
    }
    fn nominal_truth(&self) -> Truth {
        Truth::Chain(self.ode)
    }
    fn default_prior(&self) -> (Vec<f64>, Vec<f64>) {
        // Every pendulum as the single pendulum: θ = 0.1 ± 0.1 rad, ω = 0 ± 0.5 rad/s.
        let n = 2 * M;
        let mean = (0..n).map(|i| if i % 2 == 0 { 0.1 } else { 0.0 }).collect();
        let std = (0..n).map(|i| if i % 2 == 0 { 0.1 } else { 0.5 }).collect();
        (mean, std)
    }
    fn sensor_sigmas(&self) -> Vec<f64> {
        vec![self.sigma_z; M]
    }
    fn mismatch(
        &self,
        v: &mut Validator<'_>,
        path: &str,
        value: &serde_yaml::Value,
        truth: &mut Truth,
    ) {
        let m: MismatchCfg = v.section(path, Some(value));
        ChainPlant::mismatch(self, v, path, &m, truth);
    }
    fn sketch(&self, x: &[f64]) -> Vec<Vec<[f32; 2]>> {
        ChainPlant::sketch(self, x)
    }
    fn scenery(&self) -> Vec<Vec<[f32; 2]>> {
        ChainPlant::scenery(self)
    }
    fn describe(&self) -> String {
        ChainPlant::describe(self)
    }
}
