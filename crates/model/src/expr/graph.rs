//! Expressions as one shared graph: every node is built once (hash-consing),
//! so a subexpression that `f`, `F` and `h` all contain — `sin θ` in the
//! dynamics and in its derivative — is one node, computed once per
//! evaluation. Derivatives are built symbolically in the same graph.
//!
//! The constructors simplify only where the result is what the unsimplified
//! expression would compute for finite operands, up to the sign of a zero
//! (`x + 0`, `0 − x = −x`, `x·1`, `x/1`, `−(−x)`, two constants folded by the
//! same operation), plus `0·x = 0` and `0/x = 0`, which derivatives rely on
//! (`∂(c·sin θ)/∂ω` is `0`, not `0·sin θ`) and which differ from IEEE only
//! where `x` is not finite or zero.

use std::collections::HashMap;

/// A node's index in its [`Graph`].
pub type Id = u32;

/// A one-argument operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Un {
    /// `−a`
    Neg,
    /// `sin a`
    Sin,
    /// `cos a`
    Cos,
    /// `tan a`
    Tan,
    /// `asin a`
    Asin,
    /// `acos a`
    Acos,
    /// `atan a`
    Atan,
    /// `sinh a`
    Sinh,
    /// `cosh a`
    Cosh,
    /// `tanh a`
    Tanh,
    /// `exp a`
    Exp,
    /// `ln a` (`log` in the language)
    Ln,
    /// `√a`
    Sqrt,
    /// `|a|`
    Abs,
    /// `sign a` ∈ {−1, 0, 1} (0 at 0)
    Sign,
    /// `1` if `a ≥ 0`, else `0` (the derivatives of `min`, `max`)
    StepGe,
    /// `a^n` for a whole `n`, by `powi`
    Powi(i32),
}

/// A two-argument operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Bi {
    /// `a + b`
    Add,
    /// `a − b`
    Sub,
    /// `a · b`
    Mul,
    /// `a / b`
    Div,
    /// `a^b` by `powf`
    Pow,
    /// `atan2(a, b)`
    Atan2,
    /// `min(a, b)`
    Min,
    /// `max(a, b)`
    Max,
    /// `1` if `a < b`, else `0`
    Lt,
    /// `1` if `a > b`, else `0`
    Gt,
    /// `1` if `a ≤ b`, else `0`
    Le,
    /// `1` if `a ≥ b`, else `0`
    Ge,
}

/// One node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Node {
    /// A number.
    Const(f64),
    /// An input of the program: a state, an input, a parameter, `t`.
    Var(u32),
    /// `op(a)`.
    Un(Un, Id),
    /// `op(a, b)`.
    Bin(Bi, Id, Id),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Key {
    Const(u64),
    Var(u32),
    Un(Un, Id),
    Bin(Bi, Id, Id),
}

impl From<Node> for Key {
    fn from(n: Node) -> Self {
        match n {
            // −0 and 0 are different keys: they fold differently (1/−0).
            Node::Const(c) => Key::Const(c.to_bits()),
            Node::Var(v) => Key::Var(v),
            Node::Un(o, a) => Key::Un(o, a),
            Node::Bin(o, a, b) => Key::Bin(o, a, b),
        }
    }
}

impl Un {
    /// `op(a)`.
    #[inline]
    pub fn apply(self, a: f64) -> f64 {
        match self {
            Un::Neg => -a,
            Un::Sin => a.sin(),
            Un::Cos => a.cos(),
            Un::Tan => a.tan(),
            Un::Asin => a.asin(),
            Un::Acos => a.acos(),
            Un::Atan => a.atan(),
            Un::Sinh => a.sinh(),
            Un::Cosh => a.cosh(),
            Un::Tanh => a.tanh(),
            Un::Exp => a.exp(),
            Un::Ln => a.ln(),
            Un::Sqrt => a.sqrt(),
            Un::Abs => a.abs(),
            Un::Sign => {
                if a > 0.0 {
                    1.0
                } else if a < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }
            Un::StepGe => {
                if a >= 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
            Un::Powi(n) => a.powi(n),
        }
    }

    /// The name the language writes it with.
    pub fn name(self) -> &'static str {
        match self {
            Un::Neg => "-",
            Un::Sin => "sin",
            Un::Cos => "cos",
            Un::Tan => "tan",
            Un::Asin => "asin",
            Un::Acos => "acos",
            Un::Atan => "atan",
            Un::Sinh => "sinh",
            Un::Cosh => "cosh",
            Un::Tanh => "tanh",
            Un::Exp => "exp",
            Un::Ln => "log",
            Un::Sqrt => "sqrt",
            Un::Abs => "abs",
            Un::Sign => "sign",
            Un::StepGe => "step",
            Un::Powi(_) => "powi",
        }
    }
}

impl Bi {
    /// `op(a, b)`.
    #[inline]
    pub fn apply(self, a: f64, b: f64) -> f64 {
        let flag = |c: bool| if c { 1.0 } else { 0.0 };
        match self {
            Bi::Add => a + b,
            Bi::Sub => a - b,
            Bi::Mul => a * b,
            Bi::Div => a / b,
            Bi::Pow => a.powf(b),
            Bi::Atan2 => a.atan2(b),
            Bi::Min => a.min(b),
            Bi::Max => a.max(b),
            Bi::Lt => flag(a < b),
            Bi::Gt => flag(a > b),
            Bi::Le => flag(a <= b),
            Bi::Ge => flag(a >= b),
        }
    }
}

/// The shared graph.
#[derive(Debug, Clone, Default)]
pub struct Graph {
    nodes: Vec<Node>,
    index: HashMap<Key, Id>,
    derivatives: HashMap<(Id, u32), Id>,
}

impl Graph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// The node `id`.
    pub fn node(&self, id: Id) -> Node {
        self.nodes[id as usize]
    }

    /// The number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the graph has no node.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    fn intern(&mut self, n: Node) -> Id {
        let key = Key::from(n);
        if let Some(&id) = self.index.get(&key) {
            return id;
        }
        let id = self.nodes.len() as Id;
        self.nodes.push(n);
        self.index.insert(key, id);
        id
    }

    /// The constant `c`, if `id` is one.
    pub fn constant(&self, id: Id) -> Option<f64> {
        match self.node(id) {
            Node::Const(c) => Some(c),
            _ => None,
        }
    }

    fn is(&self, id: Id, c: f64) -> bool {
        self.constant(id) == Some(c)
    }

    /// The number `c`.
    pub fn num(&mut self, c: f64) -> Id {
        self.intern(Node::Const(c))
    }

    /// Program input `slot`.
    pub fn var(&mut self, slot: u32) -> Id {
        self.intern(Node::Var(slot))
    }

    /// `op(a)`, simplified.
    pub fn un(&mut self, op: Un, a: Id) -> Id {
        if let Some(c) = self.constant(a) {
            return self.num(op.apply(c));
        }
        match (op, self.node(a)) {
            (Un::Neg, Node::Un(Un::Neg, inner)) => return inner,
            (Un::Powi(1), _) => return a,
            _ => {}
        }
        self.intern(Node::Un(op, a))
    }

    /// `op(a, b)`, simplified.
    pub fn bin(&mut self, op: Bi, a: Id, b: Id) -> Id {
        if let (Some(x), Some(y)) = (self.constant(a), self.constant(b)) {
            return self.num(op.apply(x, y));
        }
        match op {
            Bi::Add if self.is(a, 0.0) => return b,
            Bi::Add if self.is(b, 0.0) => return a,
            Bi::Sub if self.is(b, 0.0) => return a,
            Bi::Sub if self.is(a, 0.0) => return self.un(Un::Neg, b),
            Bi::Mul if self.is(a, 0.0) || self.is(b, 0.0) => return self.num(0.0),
            Bi::Mul if self.is(a, 1.0) => return b,
            Bi::Mul if self.is(b, 1.0) => return a,
            Bi::Mul if self.is(a, -1.0) => return self.un(Un::Neg, b),
            Bi::Mul if self.is(b, -1.0) => return self.un(Un::Neg, a),
            Bi::Div if self.is(b, 1.0) => return a,
            Bi::Div if self.is(a, 0.0) => return self.num(0.0),
            _ => {}
        }
        self.intern(Node::Bin(op, a, b))
    }

    /// `a + b`
    pub fn add(&mut self, a: Id, b: Id) -> Id {
        self.bin(Bi::Add, a, b)
    }
    /// `a − b`
    pub fn sub(&mut self, a: Id, b: Id) -> Id {
        self.bin(Bi::Sub, a, b)
    }
    /// `a · b`
    pub fn mul(&mut self, a: Id, b: Id) -> Id {
        self.bin(Bi::Mul, a, b)
    }
    /// `a / b`
    pub fn div(&mut self, a: Id, b: Id) -> Id {
        self.bin(Bi::Div, a, b)
    }
    /// `−a`
    pub fn neg(&mut self, a: Id) -> Id {
        self.un(Un::Neg, a)
    }

    /// `a^b`: `a·a` for `b = 2` (what hand-written code computes), `powi`
    /// for other whole `b` up to 64 in size, `powf` otherwise.
    pub fn pow(&mut self, a: Id, b: Id) -> Id {
        match self.constant(b) {
            Some(2.0) => self.mul(a, a),
            Some(1.0) => a,
            Some(c) if c.fract() == 0.0 && c.abs() <= 64.0 => self.un(Un::Powi(c as i32), a),
            _ => self.bin(Bi::Pow, a, b),
        }
    }

    /// `∂e/∂(slot)`, built in the graph (memoised).
    pub fn derivative(&mut self, e: Id, slot: u32) -> Id {
        if let Some(&d) = self.derivatives.get(&(e, slot)) {
            return d;
        }
        let d = match self.node(e) {
            Node::Const(_) => self.num(0.0),
            Node::Var(v) => self.num(if v == slot { 1.0 } else { 0.0 }),
            Node::Un(op, a) => {
                let da = self.derivative(a, slot);
                if self.is(da, 0.0) {
                    da
                } else {
                    let outer = self.outer_un(op, a, e);
                    self.mul(outer, da)
                }
            }
            Node::Bin(op, a, b) => {
                let da = self.derivative(a, slot);
                let db = self.derivative(b, slot);
                self.derivative_bin(op, a, b, e, da, db)
            }
        };
        self.derivatives.insert((e, slot), d);
        d
    }

    /// `op'(a)`, where `e = op(a)`.
    fn outer_un(&mut self, op: Un, a: Id, e: Id) -> Id {
        match op {
            Un::Neg => self.num(-1.0),
            Un::Sin => self.un(Un::Cos, a),
            Un::Cos => {
                let s = self.un(Un::Sin, a);
                self.neg(s)
            }
            Un::Tan => {
                // 1/cos²(a)
                let c = self.un(Un::Cos, a);
                let c2 = self.mul(c, c);
                let one = self.num(1.0);
                self.div(one, c2)
            }
            Un::Asin | Un::Acos => {
                let one = self.num(1.0);
                let a2 = self.mul(a, a);
                let r = self.sub(one, a2);
                let s = self.un(Un::Sqrt, r);
                let inv = self.div(one, s);
                if op == Un::Asin { inv } else { self.neg(inv) }
            }
            Un::Atan => {
                let one = self.num(1.0);
                let a2 = self.mul(a, a);
                let d = self.add(one, a2);
                self.div(one, d)
            }
            Un::Sinh => self.un(Un::Cosh, a),
            Un::Cosh => self.un(Un::Sinh, a),
            Un::Tanh => {
                let one = self.num(1.0);
                let e2 = self.mul(e, e);
                self.sub(one, e2)
            }
            Un::Exp => e,
            Un::Ln => {
                let one = self.num(1.0);
                self.div(one, a)
            }
            Un::Sqrt => {
                let two = self.num(2.0);
                let d = self.mul(two, e);
                let one = self.num(1.0);
                self.div(one, d)
            }
            Un::Abs => self.un(Un::Sign, a),
            Un::Sign | Un::StepGe => self.num(0.0),
            Un::Powi(n) => {
                let c = self.num(f64::from(n));
                let p = self.pow_i(a, n - 1);
                self.mul(c, p)
            }
        }
    }

    fn pow_i(&mut self, a: Id, n: i32) -> Id {
        match n {
            0 => self.num(1.0),
            1 => a,
            2 => self.mul(a, a),
            _ => self.un(Un::Powi(n), a),
        }
    }

    fn derivative_bin(&mut self, op: Bi, a: Id, b: Id, e: Id, da: Id, db: Id) -> Id {
        match op {
            Bi::Add => self.add(da, db),
            Bi::Sub => self.sub(da, db),
            Bi::Mul => {
                let l = self.mul(da, b);
                let r = self.mul(a, db);
                self.add(l, r)
            }
            Bi::Div => {
                // da/b − a·db/b²
                let l = self.div(da, b);
                let adb = self.mul(a, db);
                let b2 = self.mul(b, b);
                let r = self.div(adb, b2);
                self.sub(l, r)
            }
            Bi::Pow => {
                // a^b·(db·ln a + b·da/a)
                let la = self.un(Un::Ln, a);
                let l = self.mul(db, la);
                let bda = self.mul(b, da);
                let r = self.div(bda, a);
                let s = self.add(l, r);
                self.mul(e, s)
            }
            Bi::Atan2 => {
                // atan2(y, x)' = (x·dy − y·dx)/(x² + y²)
                let l = self.mul(b, da);
                let r = self.mul(a, db);
                let num = self.sub(l, r);
                let x2 = self.mul(b, b);
                let y2 = self.mul(a, a);
                let den = self.add(x2, y2);
                self.div(num, den)
            }
            Bi::Min | Bi::Max => {
                // min: da where a ≤ b, else db; max: da where a ≥ b, else db.
                let diff = if op == Bi::Min {
                    self.sub(b, a)
                } else {
                    self.sub(a, b)
                };
                let w = self.un(Un::StepGe, diff);
                let one = self.num(1.0);
                let wc = self.sub(one, w);
                let l = self.mul(w, da);
                let r = self.mul(wc, db);
                self.add(l, r)
            }
            Bi::Lt | Bi::Gt | Bi::Le | Bi::Ge => self.num(0.0),
        }
    }

    /// Whether `e` depends on any of the slots for which `is_slot` holds.
    pub fn depends_on(&self, e: Id, is_slot: &dyn Fn(u32) -> bool) -> bool {
        let mut seen = vec![false; self.nodes.len()];
        let mut stack = vec![e];
        while let Some(id) = stack.pop() {
            if std::mem::replace(&mut seen[id as usize], true) {
                continue;
            }
            match self.node(id) {
                Node::Const(_) => {}
                Node::Var(v) => {
                    if is_slot(v) {
                        return true;
                    }
                }
                Node::Un(_, a) => stack.push(a),
                Node::Bin(_, a, b) => {
                    stack.push(a);
                    stack.push(b);
                }
            }
        }
        false
    }

    /// The expression `e` written out, slots named by `name` (for `estlab plant`).
    pub fn display(&self, e: Id, name: &dyn Fn(u32) -> String) -> String {
        self.show(e, name, 0)
    }

    fn show(&self, e: Id, name: &dyn Fn(u32) -> String, parent: u8) -> String {
        // Precedence levels: 1 compare, 2 sum, 3 product, 4 unary, 5 power, 6 atom.
        let (text, level) = match self.node(e) {
            Node::Const(c) => {
                if c < 0.0 {
                    (format!("{c}"), 4)
                } else {
                    (format!("{c}"), 6)
                }
            }
            Node::Var(v) => (name(v), 6),
            Node::Un(Un::Neg, a) => (format!("-{}", self.show(a, name, 5)), 4),
            Node::Un(Un::Powi(n), a) => (format!("{}^{n}", self.show(a, name, 6)), 5),
            // Written as the comparison the language has.
            Node::Un(Un::StepGe, a) => (format!("{} >= 0", self.show(a, name, 2)), 1),
            Node::Un(op, a) => (format!("{}({})", op.name(), self.show(a, name, 0)), 6),
            Node::Bin(op, a, b) => {
                let (sym, level) = match op {
                    Bi::Add => ("+", 2),
                    Bi::Sub => ("-", 2),
                    Bi::Mul => ("*", 3),
                    Bi::Div => ("/", 3),
                    Bi::Pow => ("^", 5),
                    Bi::Lt => ("<", 1),
                    Bi::Gt => (">", 1),
                    Bi::Le => ("<=", 1),
                    Bi::Ge => (">=", 1),
                    Bi::Atan2 | Bi::Min | Bi::Max => {
                        let f = match op {
                            Bi::Atan2 => "atan2",
                            Bi::Min => "min",
                            _ => "max",
                        };
                        return self.wrap(
                            format!("{f}({}, {})", self.show(a, name, 0), self.show(b, name, 0)),
                            6,
                            parent,
                        );
                    }
                };
                // Left-associative: the right operand of − and / binds tighter.
                let right = if matches!(op, Bi::Sub | Bi::Div | Bi::Pow) {
                    level + 1
                } else {
                    level
                };
                let left = if op == Bi::Pow { level + 1 } else { level };
                (
                    format!(
                        "{} {sym} {}",
                        self.show(a, name, left),
                        self.show(b, name, right)
                    ),
                    level,
                )
            }
        };
        self.wrap(text, level, parent)
    }

    fn wrap(&self, text: String, level: u8, parent: u8) -> String {
        if level < parent {
            format!("({text})")
        } else {
            text
        }
    }
}
