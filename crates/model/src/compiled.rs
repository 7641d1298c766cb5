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
//! Evaluation fills a register file from the bound template: on the stack
//! for small programs, else in one buffer per thread; no allocation per call
//! after a thread's first.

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
    /// `g(x, u)` then `A = ∂g/∂x` row-major: `n + n²` outputs.
    pub ga: Program,
    /// `h(x)`: `m` outputs.
    pub h: Program,
    /// `h(x)` then `H = ∂h/∂x` row-major: `m + m·n` outputs.
    pub hh: Program,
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
            ga: self.ga.bind(&slots),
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
    ga: Vec<f64>,
    h: Vec<f64>,
    hh: Vec<f64>,
}

thread_local! {
    static REGS: RefCell<Vec<f64>> = const { RefCell::new(Vec::new()) };
}

/// Register files up to this size live on the stack; larger ones in a
/// per-thread buffer.
const STACK_REGS: usize = 64;

/// Runs `program` from `template` with the states (and inputs) set, and
/// hands the registers to `read`.
#[inline]
pub fn eval<R>(
    program: &Program,
    template: &[f64],
    x: &[f64],
    u: &[f64],
    read: impl FnOnce(&Program, &[f64]) -> R,
) -> R {
    eval_with(
        program,
        template,
        |regs| {
            regs[..x.len()].copy_from_slice(x);
            regs[x.len()..x.len() + u.len()].copy_from_slice(u);
        },
        read,
    )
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
    if template.len() <= STACK_REGS {
        let mut buf = [0.0; STACK_REGS];
        let regs = &mut buf[..template.len()];
        regs.copy_from_slice(template);
        set(regs);
        program.run(regs);
        return read(program, regs);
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

impl Bound {
    /// The programs.
    pub fn programs(&self) -> &Programs {
        &self.programs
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
        let b = &self.bound;
        eval(&b.programs.g, &b.g, x.as_slice(), u.as_slice(), |p, r| {
            SVector::<f64, N>::from_fn(|i, _| p.output(r, i))
        })
    }
}

impl<const N: usize, const U: usize> DynamicsJacobian<N, U> for CompiledDynamics<N, U> {
    #[inline]
    fn derivative_jacobian(&self, x: &SVector<f64, N>, u: &SVector<f64, U>) -> SMatrix<f64, N, N> {
        let b = &self.bound;
        eval(&b.programs.ga, &b.ga, x.as_slice(), u.as_slice(), |p, r| {
            SMatrix::<f64, N, N>::from_fn(|i, j| p.output(r, N + i * N + j))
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

/// `h(x)` of `bound`, one reading.
#[inline]
pub fn reading<const N: usize>(bound: &Bound, x: &SVector<f64, N>, j: usize) -> f64 {
    eval(&bound.programs.h, &bound.h, x.as_slice(), &[], |p, r| {
        p.output(r, j)
    })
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
        let b = &self.discretised.dynamics.bound;
        eval(&b.programs.h, &b.h, x.as_slice(), &[], |p, r| {
            SVector::<f64, M>::from_fn(|j, _| p.output(r, j))
        })
    }

    #[inline]
    fn measurement_jacobian(&self, x: &SVector<f64, N>) -> SMatrix<f64, M, N> {
        let b = &self.discretised.dynamics.bound;
        eval(&b.programs.hh, &b.hh, x.as_slice(), &[], |p, r| {
            SMatrix::<f64, M, N>::from_fn(|j, i| p.output(r, M + j * N + i))
        })
    }
}
