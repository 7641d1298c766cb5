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
//! template ([`eval_with`]): on the stack for up to 64 registers, else in one
//! buffer per thread; no allocation per call after a thread's first. The
//! truth ([`TruthDynamics`]), which one run drives on one thread through 40
//! RK4 stages a step, owns its register files and writes only the states and
//! inputs before each call.

use crate::expr::Program;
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
        Bound {
            g: self.g.bind(&slots),
            a: self.a.bind(&slots),
            h: self.h.bind(&slots),
            hh: self.hh.bind(&slots),
            programs: Arc::clone(self),
        }
    }
}

/// [`Programs`] bound to one parameter set: their register templates.
#[derive(Debug, Clone, PartialEq)]
pub struct Bound {
    programs: Arc<Programs>,
    g: Vec<f64>,
    a: Vec<f64>,
    h: Vec<f64>,
    hh: Vec<f64>,
}

thread_local! {
    static REGS: RefCell<Vec<f64>> = const { RefCell::new(Vec::new()) };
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
        eval_with(program, template, |regs| set_slots(regs, x, u), read)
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
