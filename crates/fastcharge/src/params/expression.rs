//! Formulas of one variable `x` in the expression syntax of BPX files (Python syntax: numbers,
//! `+ - * / **`, parentheses and the functions BPX readers provide, `exp`, `tanh`, `cosh`;
//! PyBaMM's reader has no others, so a file with `sqrt` would not run there).
//!
//! Why by hand: the model's Jacobian is analytic, so a formula must give its first and second
//! derivatives; the expression crates on crates.io (evalexpr, meval, exmex) either use `^`
//! rather than Python's `**`, or give no derivatives, or are unmaintained. The grammar is a
//! dozen lines of recursive descent; the derivatives are carried as second-order jets.

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;
use std::sync::Arc;

/// A parsed formula in `x`, kept with its text (which is what is written back).
#[derive(Clone)]
pub struct Expression {
    text: String,
    root: Arc<Node>,
}

impl PartialEq for Expression {
    fn eq(&self, other: &Self) -> bool {
        self.text == other.text
    }
}

impl fmt::Debug for Expression {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Expression({:?})", self.text)
    }
}

impl Serialize for Expression {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.text)
    }
}

impl<'de> Deserialize<'de> for Expression {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        Expression::parse(&text).map_err(serde::de::Error::custom)
    }
}

/// Nesting deeper than this is refused (the parser recurses; a hostile file must not overflow
/// the stack). Published formulas nest a handful of levels; a degree-14 polynomial in Horner
/// form, 15.
const MAX_DEPTH: usize = 200;
/// Formulas with more numbers, x's and operations than this are refused: evaluation (and the
/// tree's drop) recurse as deep as the tree, which a long flat chain of `+` makes as deep as it
/// is long. Published formulas have tens; a degree-120 polynomial in Horner form, 480.
const MAX_NODES: usize = 2000;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Func {
    Exp,
    /// Only inside `u ** w` with w depending on x (exp(w ln u)); not a name in a formula.
    Log,
    Tanh,
    Cosh,
}

impl Func {
    fn by_name(name: &str) -> Option<Self> {
        Some(match name {
            "exp" => Func::Exp,
            "tanh" => Func::Tanh,
            "cosh" => Func::Cosh,
            _ => return None,
        })
    }

    /// g(u), g'(u), g''(u).
    fn jet(self, u: f64) -> (f64, f64, f64) {
        match self {
            Func::Exp => {
                let e = u.exp();
                (e, e, e)
            }
            Func::Log => (u.ln(), 1.0 / u, -1.0 / (u * u)),
            Func::Tanh => {
                let t = u.tanh();
                let d = 1.0 - t * t;
                (t, d, -2.0 * t * d)
            }
            Func::Cosh => (u.cosh(), u.sinh(), u.cosh()),
        }
    }
}

#[derive(Debug)]
enum Node {
    Num(f64),
    X,
    Neg(Box<Node>),
    Add(Box<Node>, Box<Node>),
    Sub(Box<Node>, Box<Node>),
    Mul(Box<Node>, Box<Node>),
    Div(Box<Node>, Box<Node>),
    Pow(Box<Node>, Box<Node>),
    Call(Func, Box<Node>),
}

/// Value, first and second derivative with respect to x.
#[derive(Clone, Copy, Debug)]
struct Jet(f64, f64, f64);

/// a·b where an exact zero wins over an infinity (a zero derivative times an infinite
/// factor, as d/dx x**1.5 at x = 0 times 0, is 0, not NaN).
fn mul0(a: f64, b: f64) -> f64 {
    if a == 0.0 || b == 0.0 {
        0.0
    } else {
        a * b
    }
}

impl Node {
    fn has_x(&self) -> bool {
        match self {
            Node::Num(_) => false,
            Node::X => true,
            Node::Neg(a) | Node::Call(_, a) => a.has_x(),
            Node::Add(a, b) | Node::Sub(a, b) | Node::Mul(a, b) | Node::Div(a, b) => {
                a.has_x() || b.has_x()
            }
            Node::Pow(a, b) => a.has_x() || b.has_x(),
        }
    }

    fn eval(&self, x: f64) -> Jet {
        match self {
            Node::Num(v) => Jet(*v, 0.0, 0.0),
            Node::X => Jet(x, 1.0, 0.0),
            Node::Neg(a) => {
                let Jet(v, d, dd) = a.eval(x);
                Jet(-v, -d, -dd)
            }
            Node::Add(a, b) => {
                let (u, w) = (a.eval(x), b.eval(x));
                Jet(u.0 + w.0, u.1 + w.1, u.2 + w.2)
            }
            Node::Sub(a, b) => {
                let (u, w) = (a.eval(x), b.eval(x));
                Jet(u.0 - w.0, u.1 - w.1, u.2 - w.2)
            }
            Node::Mul(a, b) => {
                let (u, w) = (a.eval(x), b.eval(x));
                Jet(
                    u.0 * w.0,
                    mul0(u.1, w.0) + mul0(u.0, w.1),
                    mul0(u.2, w.0) + 2.0 * mul0(u.1, w.1) + mul0(u.0, w.2),
                )
            }
            Node::Div(a, b) => {
                let (u, w) = (a.eval(x), b.eval(x));
                let q = u.0 / w.0;
                let dq = (u.1 - mul0(q, w.1)) / w.0;
                let ddq = (u.2 - 2.0 * mul0(dq, w.1) - mul0(q, w.2)) / w.0;
                Jet(q, dq, ddq)
            }
            Node::Pow(a, b) => {
                let u = a.eval(x);
                if !b.has_x() {
                    let p = b.eval(x).0;
                    return power(u, p);
                }
                // u**w = exp(w ln u), u > 0
                let w = b.eval(x);
                let l = Func::Log.jet(u.0);
                let ln_u = chain(l, u);
                let h = Jet(
                    w.0 * ln_u.0,
                    mul0(w.1, ln_u.0) + mul0(w.0, ln_u.1),
                    mul0(w.2, ln_u.0) + 2.0 * mul0(w.1, ln_u.1) + mul0(w.0, ln_u.2),
                );
                chain(Func::Exp.jet(h.0), h)
            }
            Node::Call(f, a) => {
                let u = a.eval(x);
                chain(f.jet(u.0), u)
            }
        }
    }
}

/// g(u(x)) from g's jet at u and u's jet in x.
fn chain(g: (f64, f64, f64), u: Jet) -> Jet {
    Jet(g.0, mul0(g.1, u.1), mul0(g.2, u.1 * u.1) + mul0(g.1, u.2))
}

/// u**p for a constant p (integer powers as Python does them, a negative base included).
fn power(u: Jet, p: f64) -> Jet {
    if p == 0.0 {
        return Jet(1.0, 0.0, 0.0);
    }
    let (v, d, dd) = if p.fract() == 0.0 && p.abs() <= 64.0 {
        let n = p as i32;
        (
            u.0.powi(n),
            p * u.0.powi(n - 1),
            p * (p - 1.0) * u.0.powi(n - 2),
        )
    } else {
        (
            u.0.powf(p),
            p * u.0.powf(p - 1.0),
            p * (p - 1.0) * u.0.powf(p - 2.0),
        )
    };
    chain((v, d, dd), u)
}

impl Expression {
    /// Parses `text`; the error names the character position (from 1) and what was expected.
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut p = Parser {
            s: text.as_bytes(),
            i: 0,
            text,
            depth: 0,
            nodes: 0,
        };
        p.skip_ws();
        if p.i == p.s.len() {
            return Err(format!(
                "formula {}: empty (allowed: a formula in x)",
                excerpt(text)
            ));
        }
        let root = p.expr()?;
        p.skip_ws();
        if p.i < p.s.len() {
            return Err(p.error("an operator (+ - * / **) or the end"));
        }
        Ok(Expression {
            text: text.to_string(),
            root: Arc::new(root),
        })
    }

    /// The formula's text.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// Value and d/dx at x.
    pub fn eval(&self, x: f64) -> (f64, f64) {
        let Jet(v, d, _) = self.root.eval(x);
        (v, d)
    }

    /// Value, d/dx and d²/dx² at x.
    pub fn eval2(&self, x: f64) -> (f64, f64, f64) {
        let Jet(v, d, dd) = self.root.eval(x);
        (v, d, dd)
    }

    /// Whether the formula depends on x at all.
    pub fn is_constant(&self) -> bool {
        !self.root.has_x()
    }
}

/// A formula as a message shows it: whole up to 120 characters, else its start and length.
pub(crate) fn excerpt(text: &str) -> String {
    let n = text.chars().count();
    if n <= 120 {
        format!("{text:?}")
    } else {
        let head: String = text.chars().take(60).collect();
        format!("{head:?}… ({n} characters)")
    }
}

struct Parser<'a> {
    s: &'a [u8],
    i: usize,
    text: &'a str,
    /// Nesting: parentheses, function calls, signs and exponents open.
    depth: usize,
    /// Nodes built so far.
    nodes: usize,
}

impl Parser<'_> {
    fn error(&self, expected: &str) -> String {
        let found = match self.text[self.i..].chars().next() {
            None => "the end".to_string(),
            Some(c) => format!("{c:?}"),
        };
        format!(
            "formula {}: at position {}: expected {expected}, found {found}",
            excerpt(self.text),
            self.text[..self.i].chars().count() + 1
        )
    }

    fn skip_ws(&mut self) {
        while self.i < self.s.len() && self.s[self.i].is_ascii_whitespace() {
            self.i += 1;
        }
    }

    fn peek(&mut self) -> Option<u8> {
        self.skip_ws();
        self.s.get(self.i).copied()
    }

    fn is_pow(&mut self) -> bool {
        self.peek() == Some(b'*') && self.s.get(self.i + 1) == Some(&b'*')
    }

    fn enter(&mut self) -> Result<(), String> {
        self.depth += 1;
        if self.depth > MAX_DEPTH {
            return Err(self.error(&format!(
                "at most {MAX_DEPTH} levels of nested parentheses, signs and powers"
            )));
        }
        Ok(())
    }

    /// Counts a node against [`MAX_NODES`].
    fn node(&mut self, n: Node) -> Result<Node, String> {
        self.nodes += 1;
        if self.nodes > MAX_NODES {
            return Err(self.error(&format!(
                "at most {MAX_NODES} numbers, x's and operations in a formula"
            )));
        }
        Ok(n)
    }

    /// A nested `expr` (inside parentheses or a call), counted against [`MAX_DEPTH`].
    fn nested(&mut self) -> Result<Node, String> {
        self.enter()?;
        let r = self.expr();
        self.depth -= 1;
        r
    }

    /// expr := term (('+' | '-') term)*
    fn expr(&mut self) -> Result<Node, String> {
        let mut a = self.term()?;
        while let Some(c @ (b'+' | b'-')) = self.peek() {
            self.i += 1;
            let b = self.term()?;
            a = self.node(if c == b'+' {
                Node::Add(Box::new(a), Box::new(b))
            } else {
                Node::Sub(Box::new(a), Box::new(b))
            })?;
        }
        Ok(a)
    }

    /// term := unary (('*' | '/') unary)*
    fn term(&mut self) -> Result<Node, String> {
        let mut a = self.unary()?;
        loop {
            match self.peek() {
                Some(b'*') if !self.is_pow() => {
                    self.i += 1;
                    let b = self.unary()?;
                    a = self.node(Node::Mul(Box::new(a), Box::new(b)))?;
                }
                Some(b'/') => {
                    self.i += 1;
                    let b = self.unary()?;
                    a = self.node(Node::Div(Box::new(a), Box::new(b)))?;
                }
                _ => return Ok(a),
            }
        }
    }

    /// unary := ('+' | '-') unary | power  (Python: -x**2 = -(x**2))
    fn unary(&mut self) -> Result<Node, String> {
        self.enter()?;
        let r = self.unary_inner();
        self.depth -= 1;
        r
    }

    fn unary_inner(&mut self) -> Result<Node, String> {
        match self.peek() {
            Some(b'-') => {
                self.i += 1;
                let a = self.unary()?;
                self.node(Node::Neg(Box::new(a)))
            }
            Some(b'+') => {
                self.i += 1;
                self.unary()
            }
            _ => self.power(),
        }
    }

    /// power := atom ('**' unary)?  (right-associative: 2**3**2 = 2**9)
    fn power(&mut self) -> Result<Node, String> {
        let a = self.atom()?;
        if self.is_pow() {
            self.i += 2;
            let b = self.unary()?;
            return self.node(Node::Pow(Box::new(a), Box::new(b)));
        }
        Ok(a)
    }

    /// atom := number | x | name '(' expr ')' | '(' expr ')'
    fn atom(&mut self) -> Result<Node, String> {
        match self.peek() {
            Some(b'(') => {
                self.i += 1;
                let e = self.nested()?;
                if self.peek() != Some(b')') {
                    return Err(self.error("\")\""));
                }
                self.i += 1;
                Ok(e)
            }
            Some(c) if c.is_ascii_digit() || c == b'.' => self.number(),
            Some(c) if c.is_ascii_alphabetic() || c == b'_' => {
                let start = self.i;
                while self.i < self.s.len()
                    && (self.s[self.i].is_ascii_alphanumeric() || self.s[self.i] == b'_')
                {
                    self.i += 1;
                }
                let name = &self.text[start..self.i];
                if name == "x" {
                    return self.node(Node::X);
                }
                let Some(f) = Func::by_name(name) else {
                    self.i = start;
                    return Err(self.error(&format!(
                        "x, a number or one of BPX's functions exp, tanh, cosh (not {name:?})"
                    )));
                };
                if self.peek() != Some(b'(') {
                    return Err(self.error(&format!("\"(\" after {name}")));
                }
                self.i += 1;
                let a = self.nested()?;
                if self.peek() != Some(b')') {
                    return Err(self.error(&format!(
                        "\")\" closing {name}( (functions take one argument)"
                    )));
                }
                self.i += 1;
                self.node(Node::Call(f, Box::new(a)))
            }
            _ => Err(self.error("x, a number, a function or \"(\"")),
        }
    }

    /// A Python float literal: digits, an optional fraction, an optional exponent.
    fn number(&mut self) -> Result<Node, String> {
        let start = self.i;
        let digits = |p: &mut Self| {
            let s = p.i;
            while p.i < p.s.len() && p.s[p.i].is_ascii_digit() {
                p.i += 1;
            }
            p.i - s
        };
        let mut n = digits(self);
        if self.s.get(self.i) == Some(&b'.') {
            self.i += 1;
            n += digits(self);
        }
        if n == 0 {
            self.i = start;
            return Err(self.error("a number"));
        }
        if matches!(self.s.get(self.i), Some(b'e' | b'E')) {
            let mark = self.i;
            self.i += 1;
            if matches!(self.s.get(self.i), Some(b'+' | b'-')) {
                self.i += 1;
            }
            if digits(self) == 0 {
                self.i = mark + 1;
                return Err(self.error("the exponent's digits"));
            }
        }
        let v: f64 = self.text[start..self.i]
            .parse()
            .map_err(|_| self.error("a number"))?;
        self.node(Node::Num(v))
    }
}

/// Writes a number so that it reads back bit for bit (Rust's shortest round-trip form).
pub fn number(v: f64) -> String {
    format!("{v:e}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd(e: &Expression, x: f64) -> (f64, f64) {
        let h = 1e-5 * x.abs().max(1.0);
        let d = (e.eval(x + h).0 - e.eval(x - h).0) / (2.0 * h);
        let dd = (e.eval(x + h).0 - 2.0 * e.eval(x).0 + e.eval(x - h).0) / (h * h);
        (d, dd)
    }

    /// Python's precedence and associativity: unary minus below `**`, `**` right-associative.
    #[test]
    fn precedence_is_pythons() {
        let v = |s: &str| Expression::parse(s).unwrap().eval(3.0).0;
        assert_eq!(v("-x**2"), -9.0);
        assert_eq!(v("2**3**2"), 512.0);
        assert_eq!(v("2**-1"), 0.5);
        assert_eq!(v("1 - 2 - 3"), -4.0);
        assert_eq!(v("12 / 2 / 3"), 2.0);
        assert_eq!(v("(-x)**2"), 9.0);
        assert_eq!(v("2 * x ** 2 + 1e-1 * x"), 18.3);
        assert_eq!(v("1.5E+1 + .5 + 3."), 18.5);
    }

    /// The derivatives agree with finite differences on the formulas BPX files carry.
    #[test]
    fn derivatives_match_finite_differences() {
        for (s, x) in [
            (
                "9.47e-01 * exp(-1.59e+02 * x) - 0.35 + 0.164 * tanh(-45.5 * (x - 0.0324))",
                0.2,
            ),
            (
                "0.1297 * (x / 1000) ** 3 - 2.51 * (x / 1000) ** 1.5 + 3.329 * (x / 1000)",
                1200.0,
            ),
            (
                "(-0.1112 * x + 0.02914 + 0.3561 * exp(-((x - 0.08309) ** 2) / 0.004616)) / 1000",
                0.1,
            ),
            ("x ** x + x ** 0.5 / cosh(x) - tanh(2 * x) ** 3", 0.7),
            ("1 / (1 + x ** 2)", 0.3),
        ] {
            let e = Expression::parse(s).unwrap();
            let (_, d, dd) = e.eval2(x);
            let (fd1, fd2) = fd(&e, x);
            assert!(
                (d - fd1).abs() <= 1e-6 * d.abs().max(1e-3),
                "{s}: {d} vs {fd1}"
            );
            assert!(
                (dd - fd2).abs() <= 1e-3 * dd.abs().max(1e-2),
                "{s}: {dd} vs {fd2}"
            );
        }
    }

    /// x**1.5 at x = 0 has a zero slope, not NaN.
    #[test]
    fn zero_times_infinite_slope_is_zero() {
        let e = Expression::parse("3 * x ** 1.5").unwrap();
        let (v, d, _) = e.eval2(0.0);
        assert_eq!((v, d), (0.0, 0.0));
    }

    /// Errors name the character and what was expected.
    #[test]
    fn errors_name_the_position() {
        let e = Expression::parse("2 * y").unwrap_err();
        assert!(e.contains("position 5") && e.contains("\"y\""), "{e}");
        let e = Expression::parse("exp(x").unwrap_err();
        assert!(e.contains("position 6") && e.contains("\")\""), "{e}");
        let e = Expression::parse("1 +").unwrap_err();
        assert!(e.contains("position 4") && e.contains("the end"), "{e}");
        let e = Expression::parse("2x").unwrap_err();
        assert!(e.contains("position 2"), "{e}");
        let e = Expression::parse("1e").unwrap_err();
        assert!(e.contains("exponent"), "{e}");
        assert!(Expression::parse("  ").unwrap_err().contains("empty"));
        assert!(Expression::parse("x ^ 2")
            .unwrap_err()
            .contains("position 3"));
    }

    /// Numbers are written so that they read back exactly.
    #[test]
    fn numbers_round_trip() {
        for v in [
            0.1,
            -1.2345678901234567e-14,
            3.0,
            6.02214076e23,
            f64::MIN_POSITIVE,
        ] {
            let e = Expression::parse(&number(v)).unwrap();
            assert_eq!(e.eval(0.0).0, v);
        }
    }
}
