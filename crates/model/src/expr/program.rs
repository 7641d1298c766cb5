//! A flat program compiled once from a [`Graph`]'s output nodes: one
//! instruction per node the outputs need, in dependency order, each writing
//! its own register. Evaluating it is a loop over the instructions, with no
//! tree walk and no allocation.
//!
//! The instructions that depend only on *static* inputs (the parameters) and
//! constants come first; [`Program::bind`] runs them once per parameter set
//! (the filters' nominal one, a mismatched truth's), and [`Program::run`]
//! runs only the rest per call.

use super::graph::{Bi, Graph, Id, Node, Un};

/// One instruction. The operations are flat variants, not `Un(op)` and
/// `Bin(op)`: the loop dispatches once per instruction, not twice.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Ins {
    Const(f64),
    Copy(u32),
    Neg(u32),
    Sin(u32),
    Cos(u32),
    Powi(u32, i32),
    /// The other one-argument operations.
    Un(Un, u32),
    Add(u32, u32),
    Sub(u32, u32),
    Mul(u32, u32),
    Div(u32, u32),
    /// The other two-argument operations.
    Bin(Bi, u32, u32),
}

impl Ins {
    fn un(op: Un, a: u32) -> Self {
        match op {
            Un::Neg => Ins::Neg(a),
            Un::Sin => Ins::Sin(a),
            Un::Cos => Ins::Cos(a),
            Un::Powi(n) => Ins::Powi(a, n),
            other => Ins::Un(other, a),
        }
    }

    fn bin(op: Bi, a: u32, b: u32) -> Self {
        match op {
            Bi::Add => Ins::Add(a, b),
            Bi::Sub => Ins::Sub(a, b),
            Bi::Mul => Ins::Mul(a, b),
            Bi::Div => Ins::Div(a, b),
            other => Ins::Bin(other, a, b),
        }
    }
}

/// The register files [`Program::run_lanes`] runs side by side.
pub const LANES: usize = 16;

#[inline(always)]
fn map1(out: &mut [f64], a: &[f64; LANES], f: impl Fn(f64) -> f64) {
    for (o, x) in out.iter_mut().zip(a) {
        *o = f(*x);
    }
}

#[inline(always)]
fn map2(out: &mut [f64], a: &[f64; LANES], b: &[f64; LANES], f: impl Fn(f64, f64) -> f64) {
    for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
        *o = f(*x, *y);
    }
}

/// A compiled program.
#[derive(Debug, Clone, PartialEq)]
pub struct Program {
    slots: usize,
    code: Vec<Ins>,
    statics: usize,
    outputs: Vec<u32>,
}

impl Program {
    /// Compiles the nodes `outputs` of `graph`, whose inputs are the slots
    /// `0..slots`; a slot for which `is_static` holds is fixed by
    /// [`bind`](Self::bind).
    pub fn compile(
        graph: &Graph,
        outputs: &[Id],
        slots: usize,
        is_static: &dyn Fn(u32) -> bool,
    ) -> Self {
        let n = graph.len();
        let mut needed = vec![false; n];
        for &o in outputs {
            needed[o as usize] = true;
        }
        // Node ids are a topological order (a node is built after its
        // operands), so one backward sweep marks every operand.
        for id in (0..n).rev() {
            if !needed[id] {
                continue;
            }
            match graph.node(id as Id) {
                Node::Un(_, a) => needed[a as usize] = true,
                Node::Bin(_, a, b) => {
                    needed[a as usize] = true;
                    needed[b as usize] = true;
                }
                _ => {}
            }
        }
        let mut dynamic = vec![false; n];
        for id in 0..n {
            dynamic[id] = match graph.node(id as Id) {
                Node::Const(_) => false,
                Node::Var(v) => !is_static(v),
                Node::Un(_, a) => dynamic[a as usize],
                Node::Bin(_, a, b) => dynamic[a as usize] || dynamic[b as usize],
            };
        }
        let mut reg = vec![u32::MAX; n];
        let mut code = Vec::new();
        let order: Vec<usize> = (0..n)
            .filter(|&i| needed[i] && !dynamic[i])
            .chain((0..n).filter(|&i| needed[i] && dynamic[i]))
            .collect();
        let mut statics = 0;
        for id in order {
            let ins = match graph.node(id as Id) {
                Node::Var(v) => {
                    // A slot is its own register; an output that is a slot is copied.
                    reg[id] = v;
                    if outputs.contains(&(id as Id)) {
                        Ins::Copy(v)
                    } else {
                        continue;
                    }
                }
                Node::Const(c) => Ins::Const(c),
                Node::Un(op, a) => Ins::un(op, reg[a as usize]),
                Node::Bin(op, a, b) => Ins::bin(op, reg[a as usize], reg[b as usize]),
            };
            reg[id] = (slots + code.len()) as u32;
            code.push(ins);
            if !dynamic[id] {
                statics = code.len();
            }
        }
        let outputs = outputs.iter().map(|&o| reg[o as usize]).collect();
        Self {
            slots,
            code,
            statics,
            outputs,
        }
    }

    /// Registers a call needs (slots and one per instruction).
    pub fn registers(&self) -> usize {
        self.slots + self.code.len()
    }

    /// The instructions run per call (after [`bind`](Self::bind)).
    pub fn dynamic_len(&self) -> usize {
        self.code.len() - self.statics
    }

    /// A register file with the static slots set from `slots` (the others
    /// are ignored) and the static instructions run: what [`run`](Self::run)
    /// starts from.
    pub fn bind(&self, slots: &[f64]) -> Vec<f64> {
        let mut regs = vec![0.0; self.registers()];
        regs[..self.slots].copy_from_slice(&slots[..self.slots]);
        Self::exec(&self.code[..self.statics], &mut regs, self.slots);
        regs
    }

    /// Runs the dynamic instructions on `regs` (a [`bind`](Self::bind)
    /// result whose dynamic slots the caller has set).
    #[inline]
    pub fn run(&self, regs: &mut [f64]) {
        Self::exec(&self.code[self.statics..], regs, self.slots + self.statics);
    }

    #[inline]
    fn exec(code: &[Ins], regs: &mut [f64], first: usize) {
        for (i, ins) in code.iter().enumerate() {
            let r = |a: u32| regs[a as usize];
            let v = match *ins {
                Ins::Const(c) => c,
                Ins::Copy(a) => r(a),
                Ins::Neg(a) => -r(a),
                Ins::Sin(a) => r(a).sin(),
                Ins::Cos(a) => r(a).cos(),
                Ins::Powi(a, n) => r(a).powi(n),
                Ins::Un(op, a) => op.apply(r(a)),
                Ins::Add(a, b) => r(a) + r(b),
                Ins::Sub(a, b) => r(a) - r(b),
                Ins::Mul(a, b) => r(a) * r(b),
                Ins::Div(a, b) => r(a) / r(b),
                Ins::Bin(op, a, b) => op.apply(r(a), r(b)),
            };
            regs[first + i] = v;
        }
    }

    /// Runs the dynamic instructions on [`LANES`] register files side by
    /// side, stored register-major: register `r` of lane `l` is
    /// `regs[r·LANES + l]` (a [`bind`](Self::bind) result with each register
    /// repeated `LANES` times, whose dynamic slots the caller has set). Each
    /// lane computes what [`run`](Self::run) computes on its own, by the
    /// same operations in the same order, so bit for bit the same; the
    /// loop dispatches once per instruction for all the lanes.
    #[inline]
    pub fn run_lanes(&self, regs: &mut [f64]) {
        let first = self.slots + self.statics;
        assert!(regs.len() >= self.registers() * LANES);
        for (i, ins) in self.code[self.statics..].iter().enumerate() {
            let dst = (first + i) * LANES;
            // Every operand is a slot or an earlier instruction's register.
            let (src, out) = regs.split_at_mut(dst);
            let out = &mut out[..LANES];
            let lane = |a: u32| -> &[f64; LANES] {
                let a = a as usize * LANES;
                src[a..a + LANES].try_into().expect("LANES registers")
            };
            match *ins {
                Ins::Const(c) => out.fill(c),
                Ins::Copy(a) => out.copy_from_slice(lane(a)),
                Ins::Neg(a) => map1(out, lane(a), |x| -x),
                Ins::Sin(a) => map1(out, lane(a), f64::sin),
                Ins::Cos(a) => map1(out, lane(a), f64::cos),
                Ins::Powi(a, n) => map1(out, lane(a), |x| x.powi(n)),
                Ins::Un(op, a) => map1(out, lane(a), |x| op.apply(x)),
                Ins::Add(a, b) => map2(out, lane(a), lane(b), |x, y| x + y),
                Ins::Sub(a, b) => map2(out, lane(a), lane(b), |x, y| x - y),
                Ins::Mul(a, b) => map2(out, lane(a), lane(b), |x, y| x * y),
                Ins::Div(a, b) => map2(out, lane(a), lane(b), |x, y| x / y),
                Ins::Bin(op, a, b) => map2(out, lane(a), lane(b), |x, y| op.apply(x, y)),
            }
        }
    }

    /// Whether output `k` is fixed once the static slots are bound (it
    /// depends on parameters and constants only): its value is then the
    /// same in every call, the one [`bind`](Self::bind) left in its register.
    pub fn static_output(&self, k: usize) -> bool {
        (self.outputs[k] as usize) < self.slots + self.statics
    }

    /// The register of output `k` (for reading a lane of [`run_lanes`](Self::run_lanes)).
    #[inline]
    pub fn output_register(&self, k: usize) -> usize {
        self.outputs[k] as usize
    }

    /// Output `k` after [`run`](Self::run).
    #[inline]
    pub fn output(&self, regs: &[f64], k: usize) -> f64 {
        regs[self.outputs[k] as usize]
    }

    /// The number of outputs.
    pub fn outputs(&self) -> usize {
        self.outputs.len()
    }
}
