//! The expression language of model files (`docs/plants/model-files.md`):
//! parsing with source positions ([`parse`]), names resolved against a
//! [`Scope`] into one shared [`Graph`] with symbolic derivatives, and flat
//! [`Program`]s compiled from it once.
//!
//! ```text
//! + − * / ^, unary −, < > <= >= (1 or 0), parentheses, numbers
//! sin cos tan asin acos atan atan2 sinh cosh tanh exp log sqrt abs sign min max pow
//! names: t, pi, and what the scope defines; x[i ± k] for an indexed family
//! ```

mod graph;
mod parse;
mod program;

pub use graph::{Bi, Graph, Id, Node, Un};
pub use parse::{Ast, BinOp, ParseError, Span, parse};
pub use program::{LANES, Program};

use std::collections::BTreeMap;

/// What a name stands for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Symbol {
    /// A program input (state, input, parameter, `t`).
    Slot(u32),
    /// A number (`pi`).
    Const(f64),
    /// A named subexpression already in the graph (a model file's `definitions`).
    Node(Id),
    /// An indexed family of `count` slots starting at `first`.
    Family {
        /// Slot of member 0.
        first: u32,
        /// Number of members.
        count: u32,
    },
}

/// The names an expression may use.
#[derive(Debug, Clone, Default)]
pub struct Scope {
    names: BTreeMap<String, Symbol>,
    /// Names that exist but may not be used here, with the reason
    /// (`t` in the dynamics).
    refused: BTreeMap<String, String>,
    /// The value of `i` while a family's equation `x[i]: …` is expanded.
    pub index: Option<i64>,
}

/// A problem in one expression: where, and what.
#[derive(Debug, Clone, PartialEq)]
pub struct ExprError {
    /// The bad token.
    pub span: Span,
    /// What was found and what is allowed.
    pub message: String,
}

impl From<ParseError> for ExprError {
    fn from(e: ParseError) -> Self {
        Self {
            span: e.span,
            message: e.message,
        }
    }
}

/// The functions, with their number of arguments.
pub const FUNCTIONS: &[(&str, usize)] = &[
    ("sin", 1),
    ("cos", 1),
    ("tan", 1),
    ("asin", 1),
    ("acos", 1),
    ("atan", 1),
    ("atan2", 2),
    ("sinh", 1),
    ("cosh", 1),
    ("tanh", 1),
    ("exp", 1),
    ("log", 1),
    ("sqrt", 1),
    ("abs", 1),
    ("sign", 1),
    ("min", 2),
    ("max", 2),
    ("pow", 2),
];

impl Scope {
    /// A scope with `pi` only.
    pub fn new() -> Self {
        let mut s = Self::default();
        s.names
            .insert("pi".into(), Symbol::Const(std::f64::consts::PI));
        s
    }

    /// Defines `name`.
    pub fn define(&mut self, name: &str, symbol: Symbol) {
        self.names.insert(name.to_string(), symbol);
    }

    /// Makes `name` an error here, with `why`.
    pub fn refuse(&mut self, name: &str, why: &str) {
        self.names.remove(name);
        self.refused.insert(name.to_string(), why.to_string());
    }

    /// What `name` stands for.
    pub fn get(&self, name: &str) -> Option<Symbol> {
        self.names.get(name).copied()
    }

    fn unknown(&self, name: &str, span: Span) -> ExprError {
        if let Some(why) = self.refused.get(name) {
            return ExprError {
                span,
                message: format!("`{name}` cannot be used here: {why}"),
            };
        }
        if FUNCTIONS.iter().any(|(f, _)| *f == name) {
            return ExprError {
                span,
                message: format!("`{name}` is a function: write `{name}(…)`"),
            };
        }
        let mut known: Vec<&str> = self.names.keys().map(String::as_str).collect();
        if self.index.is_some() {
            known.push("i");
        }
        let nearest = nearest(name, known.iter().copied());
        ExprError {
            span,
            message: format!(
                "unknown name `{name}`{} (known: {})",
                nearest.map_or(String::new(), |n| format!(": did you mean `{n}`?")),
                known.join(", ")
            ),
        }
    }

    /// Builds `ast` into `graph`.
    pub fn build(&self, graph: &mut Graph, ast: &Ast) -> Result<Id, ExprError> {
        Ok(match ast {
            Ast::Num(v, _) => graph.num(*v),
            Ast::Name(n, span) => match (self.get(n), n.as_str()) {
                (Some(Symbol::Slot(s)), _) => graph.var(s),
                (Some(Symbol::Const(c)), _) => graph.num(c),
                (Some(Symbol::Node(id)), _) => id,
                (Some(Symbol::Family { count, .. }), _) => {
                    return Err(ExprError {
                        span: *span,
                        message: format!(
                            "`{n}` is an indexed family of {count}: name one member, `{n}[0]` … `{n}[{}]`, or `{n}[i]` in a family's equation",
                            count - 1
                        ),
                    });
                }
                (None, "i") if self.index.is_some() => graph.num(self.index.unwrap_or(0) as f64),
                (None, _) => return Err(self.unknown(n, *span)),
            },
            Ast::Index(n, idx, span) => {
                let Some(Symbol::Family { first, count }) = self.get(n) else {
                    return Err(match self.get(n) {
                        Some(_) => ExprError {
                            span: *span,
                            message: format!(
                                "`{n}` is not an indexed family: write `{n}` without `[…]`"
                            ),
                        },
                        None => self.unknown(n, *span),
                    });
                };
                let (k, uses_i) = self.index_value(idx)?;
                let count_i = i64::from(count);
                let member = if uses_i {
                    k.rem_euclid(count_i)
                } else if (0..count_i).contains(&k) {
                    k
                } else {
                    return Err(ExprError {
                        span: *span,
                        message: format!(
                            "index {k} is out of range: `{n}` has {count} members, `{n}[0]` … `{n}[{}]` (an index written with `i` is taken modulo {count})",
                            count - 1
                        ),
                    });
                };
                graph.var(first + member as u32)
            }
            Ast::Neg(a, _) => {
                let a = self.build(graph, a)?;
                graph.neg(a)
            }
            Ast::Bin(op, a, b, _) => {
                let (a, b) = (self.build(graph, a)?, self.build(graph, b)?);
                match op {
                    BinOp::Add => graph.add(a, b),
                    BinOp::Sub => graph.sub(a, b),
                    BinOp::Mul => graph.mul(a, b),
                    BinOp::Div => graph.div(a, b),
                    BinOp::Pow => graph.pow(a, b),
                    BinOp::Lt => graph.bin(Bi::Lt, a, b),
                    BinOp::Gt => graph.bin(Bi::Gt, a, b),
                    BinOp::Le => graph.bin(Bi::Le, a, b),
                    BinOp::Ge => graph.bin(Bi::Ge, a, b),
                }
            }
            Ast::Call(f, args, _, name_span) => {
                let Some(&(_, arity)) = FUNCTIONS.iter().find(|(g, _)| g == f) else {
                    let near = nearest(f, FUNCTIONS.iter().map(|(g, _)| *g));
                    return Err(ExprError {
                        span: *name_span,
                        message: format!(
                            "unknown function `{f}`{} (known: {})",
                            near.map_or(String::new(), |n| format!(": did you mean `{n}`?")),
                            FUNCTIONS
                                .iter()
                                .map(|(g, _)| *g)
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    });
                };
                if args.len() != arity {
                    return Err(ExprError {
                        span: *name_span,
                        message: format!(
                            "`{f}` takes {arity} argument{}, not {}",
                            if arity == 1 { "" } else { "s" },
                            args.len()
                        ),
                    });
                }
                let a = self.build(graph, &args[0])?;
                let b = match args.get(1) {
                    Some(x) => Some(self.build(graph, x)?),
                    None => None,
                };
                let un = |op| (op, a);
                let (op, x) = match f.as_str() {
                    "sin" => un(Un::Sin),
                    "cos" => un(Un::Cos),
                    "tan" => un(Un::Tan),
                    "asin" => un(Un::Asin),
                    "acos" => un(Un::Acos),
                    "atan" => un(Un::Atan),
                    "sinh" => un(Un::Sinh),
                    "cosh" => un(Un::Cosh),
                    "tanh" => un(Un::Tanh),
                    "exp" => un(Un::Exp),
                    "log" => un(Un::Ln),
                    "sqrt" => un(Un::Sqrt),
                    "abs" => un(Un::Abs),
                    "sign" => un(Un::Sign),
                    two => {
                        let b = b.unwrap_or(a);
                        return Ok(match two {
                            "atan2" => graph.bin(Bi::Atan2, a, b),
                            "min" => graph.bin(Bi::Min, a, b),
                            "max" => graph.bin(Bi::Max, a, b),
                            _ => graph.pow(a, b),
                        });
                    }
                };
                graph.un(op, x)
            }
        })
    }

    /// The value of an index expression, and whether it uses `i`.
    fn index_value(&self, ast: &Ast) -> Result<(i64, bool), ExprError> {
        let bad = |span: Span, what: &str| ExprError {
            span,
            message: format!(
                "{what}: an index is a whole number, `i`, or `i` plus or minus whole numbers"
            ),
        };
        match ast {
            Ast::Num(v, span) => {
                if v.fract() == 0.0 && v.abs() < 1e9 {
                    Ok((*v as i64, false))
                } else {
                    Err(bad(*span, &format!("{v} is not a whole number")))
                }
            }
            Ast::Name(n, span) if n == "i" => match self.index {
                Some(i) => Ok((i, true)),
                None => Err(ExprError {
                    span: *span,
                    message: "`i` is only defined in a family's equation (`x[i]: …`)".into(),
                }),
            },
            Ast::Neg(a, _) => {
                let (v, u) = self.index_value(a)?;
                Ok((-v, u))
            }
            Ast::Bin(op @ (BinOp::Add | BinOp::Sub | BinOp::Mul), a, b, span) => {
                let (x, ua) = self.index_value(a)?;
                let (y, ub) = self.index_value(b)?;
                let v = match op {
                    BinOp::Add => x.checked_add(y),
                    BinOp::Sub => x.checked_sub(y),
                    _ => x.checked_mul(y),
                };
                match v {
                    Some(v) => Ok((v, ua || ub)),
                    None => Err(bad(*span, "the index overflows")),
                }
            }
            other => Err(bad(other.span(), "not an index")),
        }
    }
}

/// The known name closest to `name` (edit distance at most a third of its
/// length, at least 1), for "did you mean".
pub fn nearest<'a>(name: &str, known: impl Iterator<Item = &'a str>) -> Option<&'a str> {
    let limit = (name.chars().count() / 3).max(1);
    known
        .map(|k| (edit_distance(name, k), k))
        .filter(|(d, _)| *d <= limit)
        .min_by_key(|(d, _)| *d)
        .map(|(_, k)| k)
}

fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.iter().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// `text` with a caret line under `span` (for error messages).
pub fn caret(text: &str, span: Span) -> String {
    let start = span.start.min(text.len());
    let width = span.end.saturating_sub(span.start).max(1);
    let lead = text[..start].chars().count();
    format!("    {text}\n    {}{}", " ".repeat(lead), "^".repeat(width))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scope() -> Scope {
        let mut s = Scope::new();
        s.define("theta", Symbol::Slot(0));
        s.define("omega", Symbol::Slot(1));
        s.define("u", Symbol::Slot(2));
        s.define("g", Symbol::Slot(3));
        s.define("x", Symbol::Family { first: 4, count: 5 });
        s
    }

    fn compile(text: &str, s: &Scope) -> (Graph, Id) {
        let mut g = Graph::new();
        let id = s.build(&mut g, &parse(text).unwrap()).unwrap();
        (g, id)
    }

    /// Binds with NaN in every dynamic slot, then runs with `slots`: a node
    /// wrongly classed as static would carry the NaN into the result.
    fn eval(g: &Graph, id: Id, slots: &[f64]) -> f64 {
        let is_static = |s: u32| s == 3;
        let p = Program::compile(g, &[id], slots.len(), &is_static);
        let poisoned: Vec<f64> = (0..slots.len())
            .map(|s| {
                if is_static(s as u32) {
                    slots[s]
                } else {
                    f64::NAN
                }
            })
            .collect();
        let mut regs = p.bind(&poisoned);
        regs[..slots.len()].copy_from_slice(slots);
        p.run(&mut regs);
        p.output(&regs, 0)
    }

    const FUNCS: &[&str] = &[
        "sin(theta)*cos(omega)",
        "tan(theta/3)",
        "asin(theta/2) + acos(omega/4)",
        "atan(theta*omega)",
        "atan2(theta, omega - 3)",
        "sinh(theta) - cosh(omega/2) + tanh(theta*omega)",
        "exp(theta/2)*log(omega + 5)",
        "sqrt(theta^2 + omega^2 + 1)",
        "abs(theta - 0.2) * sign(omega)",
        "min(theta, omega) + max(theta*2, omega)",
        "pow(omega + 4, theta) + (omega + 4)^1.5 + theta^3 - theta^-2",
        "g*sin(theta) - 0.1*omega + u/(2*g)",
        "-theta^2 / (1 + omega^2)",
    ];

    #[test]
    fn values_match_hand_written_rust() {
        let s = scope();
        let (th, om, u, g) = (0.7_f64, -1.3_f64, 2.5_f64, 9.81_f64);
        let slots = [th, om, u, g, 0.0, 0.0, 0.0, 0.0, 0.0];
        let want = [
            th.sin() * om.cos(),
            (th / 3.0).tan(),
            (th / 2.0).asin() + (om / 4.0).acos(),
            (th * om).atan(),
            th.atan2(om - 3.0),
            th.sinh() - (om / 2.0).cosh() + (th * om).tanh(),
            (th / 2.0).exp() * (om + 5.0).ln(),
            (th * th + om * om + 1.0).sqrt(),
            -(th - 0.2).abs(),
            th.min(om) + (th * 2.0).max(om),
            (om + 4.0).powf(th) + (om + 4.0).powf(1.5) + th.powi(3) - th.powi(-2),
            g * th.sin() - 0.1 * om + u / (2.0 * g),
            -(th * th) / (1.0 + om * om),
        ];
        for (text, want) in FUNCS.iter().zip(want) {
            let (gr, id) = compile(text, &s);
            let got = eval(&gr, id, &slots);
            assert!(
                (got - want).abs() <= 1e-15 * want.abs().max(1.0),
                "{text}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn derivatives_match_central_differences() {
        // Every function's derivative rule against a central difference, in
        // each of two variables, at two points away from kinks.
        let s = scope();
        for point in [[0.7, -1.3], [-0.4, 0.9]] {
            for text in FUNCS {
                let (mut gr, id) = compile(text, &s);
                for v in 0..2u32 {
                    let d = gr.derivative(id, v);
                    let mut slots = [point[0], point[1], 2.5, 9.81, 0.0, 0.0, 0.0, 0.0, 0.0];
                    let exact = eval(&gr, d, &slots);
                    let h = 1e-6;
                    slots[v as usize] += h;
                    let up = eval(&gr, id, &slots);
                    slots[v as usize] -= 2.0 * h;
                    let down = eval(&gr, id, &slots);
                    let fd = (up - down) / (2.0 * h);
                    assert!(
                        (exact - fd).abs() <= 1e-7 * fd.abs().max(1.0),
                        "d({text})/d{v} at {point:?}: {exact} vs {fd}"
                    );
                }
            }
        }
    }

    #[test]
    fn shared_subexpressions_are_one_node() {
        let s = scope();
        let mut g = Graph::new();
        let a = s.build(&mut g, &parse("sin(theta) * g").unwrap()).unwrap();
        let before = g.len();
        let b = s.build(&mut g, &parse("sin(theta)*g").unwrap()).unwrap();
        assert_eq!(a, b);
        assert_eq!(g.len(), before);
        // d/dθ of g·sin θ reuses cos θ's node and adds one product.
        let d = g.derivative(a, 0);
        let cos = s.build(&mut g, &parse("cos(theta)").unwrap()).unwrap();
        assert_eq!(g.node(d), Node::Bin(Bi::Mul, cos, g.var(3)));
        // Nothing depends on ω: the derivative is the constant 0.
        assert_eq!(g.constant(g.clone().derivative(a, 1)), Some(0.0));
    }

    #[test]
    fn statics_run_once_at_bind() {
        let s = scope();
        let (g, id) = compile("(g/2)*sin(theta) + g^2", &s);
        let p = Program::compile(&g, &[id], 9, &|v| v == 3);
        // g/2 and g·g (and the constant 2) are static; sin θ, the product and the sum are not.
        assert_eq!(p.dynamic_len(), 3);
    }

    #[test]
    fn families_index_modulo_their_count() {
        let mut s = scope();
        s.index = Some(4);
        let (g, id) = compile("x[i+1] - x[i-2]", &s);
        let slots = [0.0, 0.0, 0.0, 0.0, 10.0, 11.0, 12.0, 13.0, 14.0];
        // i = 4: x[0] − x[2].
        assert_eq!(eval(&g, id, &slots), 10.0 - 12.0);
        let e = s
            .build(&mut Graph::new(), &parse("x[7]").unwrap())
            .unwrap_err();
        assert!(
            e.message.contains("index 7 is out of range"),
            "{}",
            e.message
        );
    }

    #[test]
    fn name_errors_say_what_is_known() {
        let s = scope();
        let e = s
            .build(&mut Graph::new(), &parse("2*thta").unwrap())
            .unwrap_err();
        assert_eq!(e.span, Span { start: 2, end: 6 });
        assert!(e.message.contains("did you mean `theta`?"), "{}", e.message);
        assert!(
            e.message.contains("known: g, omega, pi, theta, u, x"),
            "{}",
            e.message
        );
        let e = s
            .build(&mut Graph::new(), &parse("sine(theta)").unwrap())
            .unwrap_err();
        assert!(
            e.message
                .contains("unknown function `sine`: did you mean `sin`?"),
            "{}",
            e.message
        );
        let e = s
            .build(&mut Graph::new(), &parse("atan2(theta)").unwrap())
            .unwrap_err();
        assert!(
            e.message.contains("`atan2` takes 2 arguments, not 1"),
            "{}",
            e.message
        );
        assert_eq!(
            caret("2*thta", Span { start: 2, end: 6 }),
            "    2*thta\n      ^^^^"
        );
    }

    #[test]
    fn display_round_trips_through_the_parser() {
        let s = scope();
        for text in FUNCS {
            let (mut g, e) = compile(text, &s);
            let names = |v: u32| ["theta", "omega", "u", "g"][v as usize].to_string();
            // The expression and its derivatives (which use `>= 0` for min and max).
            let d0 = g.derivative(e, 0);
            let d1 = g.derivative(e, 1);
            for id in [e, d0, d1] {
                let shown = g.display(id, &names);
                let ast = parse(&shown).unwrap_or_else(|err| panic!("{shown}: {err:?}"));
                let again = s.build(&mut g, &ast).unwrap();
                let slots = [0.7, -1.3, 2.5, 9.81, 0.0, 0.0, 0.0, 0.0, 0.0];
                let (a, b) = (eval(&g, id, &slots), eval(&g, again, &slots));
                assert!(
                    (a - b).abs() <= 1e-14 * a.abs().max(1.0),
                    "{text} → {shown}: {a} vs {b}"
                );
            }
        }
    }
}
