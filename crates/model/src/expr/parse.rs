//! The expression language's parser: text to an [`Ast`] whose every node
//! keeps the byte range it came from, so that a problem found later (an
//! unknown name, a wrong number of arguments) can be shown with a caret under
//! the token (`docs/plants/model-files.md`).
//!
//! ```text
//! expr    = compare
//! compare = sum (("<" | ">" | "<=" | ">=") sum)?
//! sum     = product (("+" | "-") product)*
//! product = unary (("*" | "/") unary)*
//! unary   = ("-" | "+") unary | power
//! power   = primary ("^" unary)?              right-associative: 2^3^2 = 2^9
//! primary = number | name | name "(" expr ("," expr)* ")" | name "[" expr "]" | "(" expr ")"
//! ```
//!
//! `-x^2` is `-(x^2)`, as on paper.

/// A byte range `[start, end)` of the expression text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Span {
    /// First byte.
    pub start: usize,
    /// One past the last byte.
    pub end: usize,
}

impl Span {
    fn join(self, other: Span) -> Span {
        Span {
            start: self.start.min(other.start),
            end: self.end.max(other.end),
        }
    }
}

/// A binary operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BinOp {
    /// `+`
    Add,
    /// `-`
    Sub,
    /// `*`
    Mul,
    /// `/`
    Div,
    /// `^`
    Pow,
    /// `<`
    Lt,
    /// `>`
    Gt,
    /// `<=`
    Le,
    /// `>=`
    Ge,
}

/// A parsed expression.
#[derive(Debug, Clone, PartialEq)]
pub enum Ast {
    /// A number.
    Num(f64, Span),
    /// A name: `t`, `pi`, a state, an input or a parameter.
    Name(String, Span),
    /// A member of an indexed family, `x[i+1]`.
    Index(String, Box<Ast>, Span),
    /// `-a`.
    Neg(Box<Ast>, Span),
    /// `a op b`.
    Bin(BinOp, Box<Ast>, Box<Ast>, Span),
    /// `f(a, …)`; the second span is the function name's.
    Call(String, Vec<Ast>, Span, Span),
}

impl Ast {
    /// The text range of the node.
    pub fn span(&self) -> Span {
        match self {
            Ast::Num(_, s)
            | Ast::Name(_, s)
            | Ast::Index(_, _, s)
            | Ast::Neg(_, s)
            | Ast::Bin(_, _, _, s)
            | Ast::Call(_, _, s, _) => *s,
        }
    }
}

/// What is wrong with an expression, and where.
#[derive(Debug, Clone, PartialEq)]
pub struct ParseError {
    /// The bad token.
    pub span: Span,
    /// What was found and what is allowed.
    pub message: String,
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Num(f64),
    Name(String),
    Op(&'static str),
    End,
}

fn lex(text: &str) -> Result<Vec<(Tok, Span)>, ParseError> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        let start = i;
        if c.is_ascii_whitespace() {
            i += 1;
            continue;
        }
        if c.is_ascii_digit() || (c == b'.' && b.get(i + 1).is_some_and(u8::is_ascii_digit)) {
            while i < b.len() && (b[i].is_ascii_digit() || b[i] == b'.') {
                i += 1;
            }
            if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
                let mut j = i + 1;
                if j < b.len() && (b[j] == b'+' || b[j] == b'-') {
                    j += 1;
                }
                if j < b.len() && b[j].is_ascii_digit() {
                    i = j;
                    while i < b.len() && b[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let s = &text[start..i];
            let span = Span { start, end: i };
            match s.parse::<f64>() {
                Ok(v) => out.push((Tok::Num(v), span)),
                Err(_) => {
                    return Err(ParseError {
                        span,
                        message: format!("`{s}` is not a number"),
                    });
                }
            }
            continue;
        }
        if c.is_ascii_alphabetic() || c == b'_' {
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                i += 1;
            }
            out.push((
                Tok::Name(text[start..i].to_string()),
                Span { start, end: i },
            ));
            continue;
        }
        let two = text.get(i..i + 2).unwrap_or("");
        let op: &'static str = match two {
            "<=" => "<=",
            ">=" => ">=",
            "**" => {
                return Err(ParseError {
                    span: Span { start, end: i + 2 },
                    message: "`**` is not an operator here: write powers as `a^b`".into(),
                });
            }
            "==" | "!=" | "&&" | "||" => {
                return Err(ParseError {
                    span: Span { start, end: i + 2 },
                    message: format!(
                        "`{two}` is not an operator here (allowed: + - * / ^ < > <= >=)"
                    ),
                });
            }
            _ => match c {
                b'+' => "+",
                b'-' => "-",
                b'*' => "*",
                b'/' => "/",
                b'^' => "^",
                b'(' => "(",
                b')' => ")",
                b'[' => "[",
                b']' => "]",
                b',' => ",",
                b'<' => "<",
                b'>' => ">",
                _ => {
                    let ch = text[i..].chars().next().unwrap_or('?');
                    return Err(ParseError {
                        span: Span {
                            start,
                            end: i + ch.len_utf8(),
                        },
                        message: format!(
                            "`{ch}` is not allowed in an expression (allowed: numbers, names, + - * / ^ < > <= >=, parentheses, f(a, b) and x[i])"
                        ),
                    });
                }
            },
        };
        i += op.len();
        out.push((Tok::Op(op), Span { start, end: i }));
    }
    out.push((
        Tok::End,
        Span {
            start: b.len(),
            end: b.len() + 1,
        },
    ));
    Ok(out)
}

struct Parser {
    toks: Vec<(Tok, Span)>,
    pos: usize,
    depth: usize,
}

/// Nesting deeper than this is refused (the parser, the graph builder and
/// the derivatives recurse).
const MAX_DEPTH: usize = 200;

impl Parser {
    fn peek(&self) -> &Tok {
        &self.toks[self.pos].0
    }
    fn span(&self) -> Span {
        self.toks[self.pos].1
    }
    fn next(&mut self) -> (Tok, Span) {
        let t = self.toks[self.pos].clone();
        if self.pos + 1 < self.toks.len() {
            self.pos += 1;
        }
        t
    }
    fn is_op(&self, op: &str) -> bool {
        matches!(self.peek(), Tok::Op(o) if *o == op)
    }
    fn found(&self) -> String {
        match self.peek() {
            Tok::Num(v) => format!("the number {v}"),
            Tok::Name(n) => format!("the name `{n}`"),
            Tok::Op(o) => format!("`{o}`"),
            Tok::End => "the end of the expression".into(),
        }
    }
    fn expect(&mut self, op: &str, what: &str) -> Result<Span, ParseError> {
        if self.is_op(op) {
            Ok(self.next().1)
        } else {
            Err(ParseError {
                span: self.span(),
                message: format!("expected `{op}` {what}, found {}", self.found()),
            })
        }
    }

    fn compare(&mut self) -> Result<Ast, ParseError> {
        let a = self.sum()?;
        let op = match self.peek() {
            Tok::Op("<") => BinOp::Lt,
            Tok::Op(">") => BinOp::Gt,
            Tok::Op("<=") => BinOp::Le,
            Tok::Op(">=") => BinOp::Ge,
            _ => return Ok(a),
        };
        self.next();
        let b = self.sum()?;
        let span = a.span().join(b.span());
        Ok(Ast::Bin(op, Box::new(a), Box::new(b), span))
    }

    fn sum(&mut self) -> Result<Ast, ParseError> {
        let mut a = self.product()?;
        loop {
            let op = match self.peek() {
                Tok::Op("+") => BinOp::Add,
                Tok::Op("-") => BinOp::Sub,
                _ => return Ok(a),
            };
            self.next();
            let b = self.product()?;
            let span = a.span().join(b.span());
            a = Ast::Bin(op, Box::new(a), Box::new(b), span);
        }
    }

    fn product(&mut self) -> Result<Ast, ParseError> {
        let mut a = self.unary()?;
        loop {
            let op = match self.peek() {
                Tok::Op("*") => BinOp::Mul,
                Tok::Op("/") => BinOp::Div,
                _ => return Ok(a),
            };
            self.next();
            let b = self.unary()?;
            let span = a.span().join(b.span());
            a = Ast::Bin(op, Box::new(a), Box::new(b), span);
        }
    }

    fn unary(&mut self) -> Result<Ast, ParseError> {
        self.depth += 1;
        if self.depth > MAX_DEPTH {
            return Err(ParseError {
                span: self.span(),
                message: format!(
                    "the expression nests deeper than {MAX_DEPTH} levels: split it with parameters or simplify it"
                ),
            });
        }
        let out = self.unary_inner();
        self.depth -= 1;
        out
    }

    fn unary_inner(&mut self) -> Result<Ast, ParseError> {
        if self.is_op("-") {
            let s = self.next().1;
            let a = self.unary()?;
            let span = s.join(a.span());
            return Ok(Ast::Neg(Box::new(a), span));
        }
        if self.is_op("+") {
            self.next();
            return self.unary();
        }
        self.power()
    }

    fn power(&mut self) -> Result<Ast, ParseError> {
        let a = self.primary()?;
        if self.is_op("^") {
            self.next();
            let b = self.unary()?;
            let span = a.span().join(b.span());
            return Ok(Ast::Bin(BinOp::Pow, Box::new(a), Box::new(b), span));
        }
        Ok(a)
    }

    fn primary(&mut self) -> Result<Ast, ParseError> {
        match self.peek().clone() {
            Tok::Num(v) => Ok(Ast::Num(v, self.next().1)),
            Tok::Name(n) => {
                let s = self.next().1;
                if self.is_op("(") {
                    self.next();
                    let mut args = vec![self.compare()?];
                    while self.is_op(",") {
                        self.next();
                        args.push(self.compare()?);
                    }
                    let close = self.expect(")", &format!("to close the call of `{n}`"))?;
                    Ok(Ast::Call(n, args, s.join(close), s))
                } else if self.is_op("[") {
                    self.next();
                    let idx = self.sum()?;
                    let close = self.expect("]", &format!("to close the index of `{n}`"))?;
                    Ok(Ast::Index(n, Box::new(idx), s.join(close)))
                } else {
                    Ok(Ast::Name(n, s))
                }
            }
            Tok::Op("(") => {
                self.next();
                let a = self.compare()?;
                self.expect(")", "to close the parenthesis")?;
                Ok(a)
            }
            _ => Err(ParseError {
                span: self.span(),
                message: format!("expected a number, a name or `(`, found {}", self.found()),
            }),
        }
    }
}

/// Parses one expression.
pub fn parse(text: &str) -> Result<Ast, ParseError> {
    let mut p = Parser {
        toks: lex(text)?,
        pos: 0,
        depth: 0,
    };
    let ast = p.compare()?;
    if !matches!(p.peek(), Tok::End) {
        return Err(ParseError {
            span: p.span(),
            message: format!(
                "expected an operator or the end of the expression, found {}",
                p.found()
            ),
        });
    }
    Ok(ast)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape(a: &Ast) -> String {
        match a {
            Ast::Num(v, _) => format!("{v}"),
            Ast::Name(n, _) => n.clone(),
            Ast::Index(n, i, _) => format!("{n}[{}]", shape(i)),
            Ast::Neg(a, _) => format!("(-{})", shape(a)),
            Ast::Bin(op, a, b, _) => format!("({} {op:?} {})", shape(a), shape(b)),
            Ast::Call(f, args, _, _) => format!(
                "{f}({})",
                args.iter().map(shape).collect::<Vec<_>>().join(", ")
            ),
        }
    }

    #[test]
    fn precedence_is_the_usual_one() {
        let s = |t: &str| shape(&parse(t).unwrap());
        assert_eq!(s("1 + 2 * 3"), "(1 Add (2 Mul 3))");
        assert_eq!(s("1 - 2 - 3"), "((1 Sub 2) Sub 3)");
        assert_eq!(s("8 / 4 / 2"), "((8 Div 4) Div 2)");
        assert_eq!(s("-x^2"), "(-(x Pow 2))");
        assert_eq!(s("2^3^2"), "(2 Pow (3 Pow 2))");
        assert_eq!(s("2^-1"), "(2 Pow (-1))");
        assert_eq!(s("abs(theta) > pi/2"), "(abs(theta) Gt (pi Div 2))");
        assert_eq!(s("atan2(ly - y, lx - x)"), "atan2((ly Sub y), (lx Sub x))");
        assert_eq!(s("x[i+1] * 1.5e-3"), "(x[(i Add 1)] Mul 0.0015)");
        assert_eq!(s("+.5"), "0.5");
    }

    #[test]
    fn errors_point_at_the_bad_token() {
        let e = parse("1 + * 2").unwrap_err();
        assert_eq!(e.span, Span { start: 4, end: 5 });
        assert!(e.message.contains("found `*`"), "{}", e.message);
        let e = parse("sin(x").unwrap_err();
        assert_eq!(e.span.start, 5);
        assert!(e.message.contains("to close the call of `sin`"));
        let e = parse("x ** 2").unwrap_err();
        assert_eq!(e.span, Span { start: 2, end: 4 });
        let e = parse("x $ 2").unwrap_err();
        assert_eq!(e.span, Span { start: 2, end: 3 });
        let e = parse("x y").unwrap_err();
        assert_eq!(e.span, Span { start: 2, end: 3 });
        assert!(e.message.contains("the name `y`"));
        let e = parse("").unwrap_err();
        assert!(e.message.contains("the end of the expression"));
        let deep = format!("{}x{}", "(".repeat(500), ")".repeat(500));
        assert!(
            parse(&deep)
                .unwrap_err()
                .message
                .contains("nests deeper than 200")
        );
        let ok = format!("{}x{}", "(".repeat(150), ")".repeat(150));
        assert!(parse(&ok).is_ok());
    }
}
