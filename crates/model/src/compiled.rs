//! A plant written as equations (a model file, `docs/plants/model-files.md`),
//! compiled once into flat [`Program`]s, as a filter model: [`CompiledDynamics`]
//! is `ẋ = g(x, u)` with its symbolic Jacobian `A = ∂g/∂x`; [`CompiledModel`]
//! discretises it exactly as the built-in plants are ([`Discretised`]: Euler or
//! RK4, the Jacobian by the chain rule through the stages) and measures with
//! the compiled `h` and its symbolic `H = ∂h/∂x`.
//!
//! Slots (a program's inputs), in this order: the `n` states, the `u` inputs,
//! the `p` parameters, `t`, and the `n` estimates `<state>_hat` (controller
//! laws only). The parameters are static: each parameter set (the filters'
//! nominal one, a scenario's mismatched truth) is bound once with
//! [`Programs::bind`], which also runs every instruction that depends on the
//! parameters alone.
//!
//! A filter model's call fills a register file from its program's bound
//! template: on the stack for up to 64 registers ([`eval_with`]), else in a
//! buffer per thread and program, refilled only when another bind ran that
//! program there since (`Bound::run`); no allocation per call after a
//! thread's first. An ensemble's members go through `g` sixteen at a time
//! ([`Program::run_lanes`], `CompiledModel::transition_all`). The
//! truth ([`TruthDynamics`]), which one run drives on one thread through 40
//! RK4 stages a step, owns its register files and writes only the states and
//! inputs before each call.

use crate::expr::{LANES, Program};
use crate::{Discretisation, Discretised, Dynamics, DynamicsJacobian, Model};
use nalgebra::{SMatrix, SVector};
use std::cell::RefCell;
use std::sync::Arc;

/// The compiled programs of one model file.
#[derive(Debug, Clone, PartialEq)]
pub struct Programs {
    /// States.
    pub n: usize,
    /// Inputs.
    pub u: usize,
    /// Parameters.
    pub p: usize,
    /// Readings.
    pub m: usize,
    /// `g(x, u)`: `n` outputs.
    pub g: Program,
    /// `A = ∂g/∂x` row-major: `n²` outputs (without `g`: Euler's `F` needs
    /// `A` alone, and RK4 asks for `g` and `A` of each stage separately).
    pub a: Program,
    /// `h(x)`: `m` outputs.
    pub h: Program,
    /// `h(x)` then `H = ∂h/∂x` row-major: `m + m·n` outputs.
    pub hh: Program,
    /// Where every reading is a bare state (`measure: theta`), the state
    /// each reads: `h` is then a selection and `H` constant, computed without
    /// a program.
    pub direct: Option<Vec<usize>>,
}

impl Programs {
    /// The slot of `t`.
    pub fn t_slot(&self) -> usize {
        self.n + self.u + self.p
    }

    /// The number of slots.
    pub fn slots(&self) -> usize {
        2 * self.n + self.u + self.p + 1
    }

    /// The programs bound to the parameter values `params`.
    pub fn bind(self: &Arc<Self>, params: &[f64]) -> Bound {
        let mut slots = vec![0.0; self.slots()];
        slots[self.n + self.u..self.n + self.u + self.p].copy_from_slice(params);
        let g = self.g.bind(&slots);
        let a = self.a.bind(&slots);
        // `A`'s entries that are zero at every (x, u): static outputs bound to 0.
        let nonzero: Vec<Vec<usize>> = (0..self.n)
            .map(|i| {
                (0..self.n)
                    .filter(|&j| {
                        let k = i * self.n + j;
                        !(self.a.static_output(k) && self.a.output(&a, k) == 0.0)
                    })
                    .collect()
            })
            .collect();
        let count: usize = nonzero.iter().map(Vec::len).sum();
        Bound {
            id: NEXT_BOUND.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            g_lanes: g.iter().flat_map(|&v| [v; LANES]).collect(),
            g,
            // Worth it where at most a quarter of `A` can be non-zero.
            a_rows: (4 * count <= self.n * self.n).then_some(nonzero),
            a,
            h: self.h.bind(&slots),
            hh: self.hh.bind(&slots),
            programs: Arc::clone(self),
        }
    }
}

/// Numbers the [`Bound`]s of a process, for the per-thread register files.
static NEXT_BOUND: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

/// [`Programs`] bound to one parameter set: their register templates.
#[derive(Debug, Clone)]
pub struct Bound {
    /// Which bind this is (its clones share it): a thread's register file
    /// filled from this bind's template is reused while it is the last
    /// one the thread ran ([`Bound::run`]).
    id: u64,
    programs: Arc<Programs>,
    g: Vec<f64>,
    /// `g`'s template with every register repeated [`LANES`] times, for
    /// [`Program::run_lanes`].
    g_lanes: Vec<f64>,
    /// Per row of `A`, the columns that can be non-zero, where `A` is sparse
    /// enough for [`DynamicsJacobian::derivative_jacobian_times`] to skip
    /// the others.
    a_rows: Option<Vec<Vec<usize>>>,
    a: Vec<f64>,
    h: Vec<f64>,
    hh: Vec<f64>,
}

/// Two binds are equal when their programs and templates are (whichever
/// bind made them).
impl PartialEq for Bound {
    fn eq(&self, o: &Self) -> bool {
        self.programs == o.programs
            && self.g == o.g
            && self.a == o.a
            && self.h == o.h
            && self.hh == o.hh
    }
}

thread_local! {
    static REGS: RefCell<Vec<f64>> = const { RefCell::new(Vec::new()) };
    /// Per program (`g`, `A`, `h`, `h` and `H`), the register file of the
    /// bind (its id) this thread ran last, for programs too large for the stack.
    static KEPT: RefCell<[(u64, Vec<f64>); 4]> = const {
        RefCell::new([(0, Vec::new()), (0, Vec::new()), (0, Vec::new()), (0, Vec::new())])
    };
    static LANE_REGS: RefCell<Vec<f64>> = const { RefCell::new(Vec::new()) };
}

/// Register files up to this size live on the stack; larger ones in a
/// per-thread buffer.
const STACK_REGS: usize = 64;

/// [`eval_with`] in a register file of `K` on the stack (`template.len() ≤ K`).
#[inline]
fn on_stack<const K: usize, R>(
    program: &Program,
    template: &[f64],
    set: impl FnOnce(&mut [f64]),
    read: impl FnOnce(&Program, &[f64]) -> R,
) -> R {
    let mut buf = [0.0; K];
    let regs = &mut buf[..template.len()];
    regs.copy_from_slice(template);
    set(regs);
    program.run(regs);
    read(program, regs)
}

/// Runs `program` from `template` after `set` has written the call's slots
/// (a controller's `t` and estimates), and hands the registers to `read`.
#[inline]
pub fn eval_with<R>(
    program: &Program,
    template: &[f64],
    set: impl FnOnce(&mut [f64]),
    read: impl FnOnce(&Program, &[f64]) -> R,
) -> R {
    if template.len() <= STACK_REGS / 2 {
        return on_stack::<{ STACK_REGS / 2 }, R>(program, template, set, read);
    }
    if template.len() <= STACK_REGS {
        return on_stack::<STACK_REGS, R>(program, template, set, read);
    }
    REGS.with(|cell| {
        let mut regs = cell.borrow_mut();
        regs.clear();
        regs.extend_from_slice(template);
        set(&mut regs);
        program.run(&mut regs);
        read(program, &regs)
    })
}

/// Writes the states and inputs into the first slots (element by element:
/// `copy_from_slice` calls `memmove` for these few numbers).
#[inline]
fn set_slots(regs: &mut [f64], x: &[f64], u: &[f64]) {
    for (r, v) in regs.iter_mut().zip(x.iter().chain(u)) {
        *r = *v;
    }
}

/// The truth's `ẋ = g(x, u)` and readings `h(x)` of a model file, with its
/// parameters bound: like [`CompiledDynamics`], but owning its register
/// files, since one run's truth lives on one thread.
#[derive(Debug, Clone)]
pub struct TruthDynamics<const N: usize, const U: usize> {
    bound: Arc<Bound>,
    g: RefCell<Vec<f64>>,
    h: RefCell<Vec<f64>>,
}

impl<const N: usize, const U: usize> TruthDynamics<N, U> {
    /// The truth of `bound`.
    pub fn new(bound: Arc<Bound>) -> Self {
        Self {
            g: RefCell::new(bound.g.clone()),
            h: RefCell::new(bound.h.clone()),
            bound,
        }
    }

    /// Reading `j` at `x`.
    #[inline]
    pub fn reading(&self, x: &SVector<f64, N>, j: usize) -> f64 {
        if let Some(direct) = &self.bound.programs.direct {
            return x[direct[j]];
        }
        let mut regs = self.h.borrow_mut();
        set_slots(&mut regs, x.as_slice(), &[]);
        self.bound.programs.h.run(&mut regs);
        self.bound.programs.h.output(&regs, j)
    }
}

impl<const N: usize, const U: usize> Dynamics<N, U> for TruthDynamics<N, U> {
    #[inline]
    fn derivative(&self, x: &SVector<f64, N>, u: &SVector<f64, U>) -> SVector<f64, N> {
        let mut regs = self.g.borrow_mut();
        set_slots(&mut regs, x.as_slice(), u.as_slice());
        let p = &self.bound.programs.g;
        p.run(&mut regs);
        SVector::<f64, N>::from_fn(|i, _| p.output(&regs, i))
    }
}

impl Bound {
    /// The programs.
    pub fn programs(&self) -> &Programs {
        &self.programs
    }

    /// Runs program `which` (0 `g`, 1 `A`, 2 `h`, 3 `h` and `H`) at
    /// `(x, u)` from its template, and hands the registers to `read`.
    #[inline]
    fn run<R>(
        &self,
        which: u8,
        x: &[f64],
        u: &[f64],
        read: impl FnOnce(&Program, &[f64]) -> R,
    ) -> R {
        let (program, template) = match which {
            0 => (&self.programs.g, &self.g),
            1 => (&self.programs.a, &self.a),
            2 => (&self.programs.h, &self.h),
            _ => (&self.programs.hh, &self.hh),
        };
        if template.len() <= STACK_REGS {
            return eval_with(program, template, |regs| set_slots(regs, x, u), read);
        }
        // A call writes only the dynamic slots and registers, so the static
        // ones its template set are still in place from this bind's last
        // call on this thread: the template is copied only when another
        // bind ran the program here since (a Jacobian's template holds its
        // n² entries, most of them constant).
        KEPT.with(|cell| {
            let mut kept = cell.borrow_mut();
            let (id, regs) = &mut kept[usize::from(which.min(3))];
            if *id != self.id || regs.len() != template.len() {
                regs.clear();
                regs.extend_from_slice(template);
                *id = self.id;
            }
            set_slots(regs, x, u);
            program.run(regs);
            read(program, regs)
        })
    }
}

/// `ẋ = g(x, u)` of a model file, with its parameters bound.
#[derive(Debug, Clone, PartialEq)]
pub struct CompiledDynamics<const N: usize, const U: usize> {
    /// The bound programs.
    pub bound: Arc<Bound>,
}

impl<const N: usize, const U: usize> Dynamics<N, U> for CompiledDynamics<N, U> {
    #[inline]
    fn derivative(&self, x: &SVector<f64, N>, u: &SVector<f64, U>) -> SVector<f64, N> {
        self.bound.run(0, x.as_slice(), u.as_slice(), |p, r| {
            SVector::<f64, N>::from_fn(|i, _| p.output(r, i))
        })
    }
}

impl<const N: usize, const U: usize> DynamicsJacobian<N, U> for CompiledDynamics<N, U> {
    #[inline]
    fn derivative_jacobian(&self, x: &SVector<f64, N>, u: &SVector<f64, U>) -> SMatrix<f64, N, N> {
        self.bound.run(1, x.as_slice(), u.as_slice(), |p, r| {
            SMatrix::<f64, N, N>::from_fn(|i, j| p.output(r, i * N + j))
        })
    }

    /// `A·B` over `A`'s entries that can be non-zero, each row's products
    /// summed in ascending column order as the dense product sums them.
    fn derivative_jacobian_times(
        &self,
        x: &SVector<f64, N>,
        u: &SVector<f64, U>,
        b: &SMatrix<f64, N, N>,
    ) -> SMatrix<f64, N, N> {
        let Some(rows) = &self.bound.a_rows else {
            return self.derivative_jacobian(x, u) * b;
        };
        self.bound.run(1, x.as_slice(), u.as_slice(), |p, r| {
            let mut out = SMatrix::<f64, N, N>::zeros();
            let mut row = [0.0; N];
            for (i, cols) in rows.iter().enumerate() {
                for (v, &k) in row.iter_mut().zip(cols) {
                    *v = p.output(r, i * N + k);
                }
                let row = &row[..cols.len()];
                for c in 0..N {
                    let col = b.column(c);
                    let mut terms = row.iter().zip(cols).map(|(a, &k)| a * col[k]);
                    if let Some(first) = terms.next() {
                        out[(i, c)] = terms.fold(first, |s, p| p + s);
                    }
                }
            }
            out
        })
    }
}

/// `f(a, b)` lane by lane, state by state.
#[inline(always)]
fn lanes2<const N: usize>(
    a: &[[f64; LANES]; N],
    b: &[[f64; LANES]; N],
    f: impl Fn(f64, f64) -> f64,
) -> [[f64; LANES]; N] {
    let mut out = [[0.0; LANES]; N];
    for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
        for l in 0..LANES {
            o[l] = f(x[l], y[l]);
        }
    }
    out
}

/// A model file as the filters' model: its dynamics discretised over `dt`,
/// measured by its compiled `h`.
#[derive(Debug, Clone, PartialEq)]
pub struct CompiledModel<const N: usize, const M: usize, const U: usize> {
    discretised: Discretised<CompiledDynamics<N, U>, 0>,
}

impl<const N: usize, const M: usize, const U: usize> CompiledModel<N, M, U> {
    /// The model of `bound`'s dynamics, discretised by `scheme` over `dt`.
    pub fn new(bound: Arc<Bound>, dt: f64, scheme: Discretisation) -> Self {
        Self {
            discretised: Discretised::new(CompiledDynamics { bound }, dt, scheme, []),
        }
    }

    /// The continuous dynamics.
    pub fn dynamics(&self) -> &CompiledDynamics<N, U> {
        &self.discretised.dynamics
    }

    /// Whether RK4's chain rule skips `A`'s entries that are zero at every
    /// state ([`DynamicsJacobian::derivative_jacobian_times`]): where at most
    /// a quarter of `A` can be non-zero.
    pub fn sparse_jacobian(&self) -> bool {
        self.discretised.dynamics.bound.a_rows.is_some()
    }
}

impl<const N: usize, const M: usize, const U: usize> Model<N, M, U> for CompiledModel<N, M, U> {
    #[inline]
    fn dt(&self) -> f64 {
        self.discretised.dt
    }

    #[inline]
    fn transition(&self, x: &SVector<f64, N>, u: &SVector<f64, U>) -> SVector<f64, N> {
        Model::<N, 0, U>::transition(&self.discretised, x, u)
    }

    #[inline]
    fn transition_jacobian(&self, x: &SVector<f64, N>, u: &SVector<f64, U>) -> SMatrix<f64, N, N> {
        Model::<N, 0, U>::transition_jacobian(&self.discretised, x, u)
    }

    #[inline]
    fn transition_with_jacobian(
        &self,
        x: &SVector<f64, N>,
        u: &SVector<f64, U>,
    ) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
        Model::<N, 0, U>::transition_with_jacobian(&self.discretised, x, u)
    }

    /// The members [`LANES`] at a time through one run of `g`'s program per
    /// stage ([`Program::run_lanes`]), the discretisation written out per
    /// component in [`transition`](Model::transition)'s order of
    /// operations (Euler's `x + g·dt`; [`crate::rk4`]'s stages): bit for bit
    /// what each member's own call gives.
    fn transition_all(&self, xs: &mut [SVector<f64, N>], u: &SVector<f64, U>) {
        let d = &self.discretised;
        let bound = &d.dynamics.bound;
        let program = &bound.programs.g;
        LANE_REGS.with(|cell| {
            let mut regs = cell.borrow_mut();
            regs.clear();
            regs.extend_from_slice(&bound.g_lanes);
            for (j, v) in u.iter().enumerate() {
                regs[(N + j) * LANES..(N + j + 1) * LANES].fill(*v);
            }
            // `g` at the lanes' states `x[i][l]`, into `out`.
            let mut g = |x: &[[f64; LANES]; N], out: &mut [[f64; LANES]; N]| {
                for (i, xi) in x.iter().enumerate() {
                    regs[i * LANES..(i + 1) * LANES].copy_from_slice(xi);
                }
                program.run_lanes(&mut regs);
                for (i, o) in out.iter_mut().enumerate() {
                    let r = program.output_register(i) * LANES;
                    o.copy_from_slice(&regs[r..r + LANES]);
                }
            };
            for chunk in xs.chunks_mut(LANES) {
                // Lanes past the chunk's members repeat its last one.
                let mut x = [[0.0; LANES]; N];
                for (i, xi) in x.iter_mut().enumerate() {
                    for (l, v) in xi.iter_mut().enumerate() {
                        *v = chunk[l.min(chunk.len() - 1)][i];
                    }
                }
                let mut k1 = [[0.0; LANES]; N];
                match d.scheme {
                    Discretisation::Euler => {
                        g(&x, &mut k1);
                        let dt = d.dt;
                        x = lanes2(&x, &k1, |x, k| x + k * dt);
                    }
                    Discretisation::Rk4 { substeps } => {
                        let substeps = substeps.max(1);
                        let h = d.dt / f64::from(substeps);
                        let (mut k2, mut k3, mut k4) = (k1, k1, k1);
                        for _ in 0..substeps {
                            g(&x, &mut k1);
                            g(&lanes2(&x, &k1, |x, k| x + k * (h / 2.0)), &mut k2);
                            g(&lanes2(&x, &k2, |x, k| x + k * (h / 2.0)), &mut k3);
                            g(&lanes2(&x, &k3, |x, k| x + k * h), &mut k4);
                            for i in 0..N {
                                for l in 0..LANES {
                                    x[i][l] +=
                                        (k1[i][l] + k2[i][l] * 2.0 + k3[i][l] * 2.0 + k4[i][l])
                                            * (h / 6.0);
                                }
                            }
                        }
                    }
                }
                for (l, member) in chunk.iter_mut().enumerate() {
                    for (i, v) in member.iter_mut().enumerate() {
                        *v = x[i][l];
                    }
                }
            }
        });
    }

    #[inline]
    fn measure(&self, x: &SVector<f64, N>) -> SVector<f64, M> {
        if let Some(direct) = &self.discretised.dynamics.bound.programs.direct {
            return SVector::<f64, M>::from_fn(|j, _| x[direct[j]]);
        }
        self.discretised
            .dynamics
            .bound
            .run(2, x.as_slice(), &[], |p, r| {
                SVector::<f64, M>::from_fn(|j, _| p.output(r, j))
            })
    }

    #[inline]
    fn measurement_jacobian(&self, x: &SVector<f64, N>) -> SMatrix<f64, M, N> {
        if let Some(direct) = &self.discretised.dynamics.bound.programs.direct {
            return SMatrix::<f64, M, N>::from_fn(|j, i| if direct[j] == i { 1.0 } else { 0.0 });
        }
        self.discretised
            .dynamics
            .bound
            .run(3, x.as_slice(), &[], |p, r| {
                SMatrix::<f64, M, N>::from_fn(|j, i| p.output(r, M + j * N + i))
            })
    }
}
