//! URScript values and the operators on them.

use std::fmt;

use super::parser::{BinOp, UnOp};

/// Longest list a script may build (a pose is 6, ur_rtde's longest is 6).
pub const MAX_LIST: usize = 10_000;

#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// What a function without `return` gives.
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    List(Vec<Value>),
    /// `p[x, y, z, rx, ry, rz]`.
    Pose([f64; 6]),
    /// A handle from `run`.
    Thread(u32),
}

impl Value {
    pub fn kind(&self) -> &'static str {
        match self {
            Value::None => "nothing",
            Value::Bool(_) => "a boolean",
            Value::Int(_) => "an integer",
            Value::Float(_) => "a float",
            Value::Str(_) => "a string",
            Value::List(_) => "a list",
            Value::Pose(_) => "a pose",
            Value::Thread(_) => "a thread",
        }
    }

    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Value::Int(v) => Some(*v as f64),
            Value::Float(v) => Some(*v),
            _ => None,
        }
    }

    /// Six numbers from a list or a pose.
    pub fn as_six(&self) -> Option<[f64; 6]> {
        match self {
            Value::Pose(p) => Some(*p),
            Value::List(items) if items.len() == 6 => {
                let mut out = [0.0; 6];
                for (o, v) in out.iter_mut().zip(items) {
                    *o = v.as_f64()?;
                }
                Some(out)
            }
            _ => None,
        }
    }

    pub fn list_of(values: &[f64]) -> Value {
        Value::List(values.iter().map(|v| Value::Float(*v)).collect())
    }

    /// The element at `index` of a list or pose.
    pub fn index(&self, index: &Value) -> Result<Value, String> {
        let i = position(index)?;
        match self {
            Value::List(items) => items.get(i).cloned().ok_or_else(|| out_of_range(i, items.len())),
            Value::Pose(p) => p.get(i).map(|v| Value::Float(*v)).ok_or_else(|| out_of_range(i, 6)),
            other => Err(format!("cannot index {}", other.kind())),
        }
    }

    /// Replaces the element at `path` (one index per level) with `value`.
    pub fn set_at(&mut self, path: &[Value], value: Value) -> Result<(), String> {
        let Some((first, rest)) = path.split_first() else {
            *self = value;
            return Ok(());
        };
        let i = position(first)?;
        match self {
            Value::List(items) => {
                let len = items.len();
                items.get_mut(i).ok_or_else(|| out_of_range(i, len))?.set_at(rest, value)
            }
            Value::Pose(p) if rest.is_empty() => {
                let v =
                    value.as_f64().ok_or_else(|| format!("a pose element must be a number, not {}", value.kind()))?;
                *p.get_mut(i).ok_or_else(|| out_of_range(i, 6))? = v;
                Ok(())
            }
            other => Err(format!("cannot assign into {}", other.kind())),
        }
    }

    pub fn truth(&self) -> Result<bool, String> {
        match self {
            Value::Bool(b) => Ok(*b),
            other => Err(format!("a condition must be a boolean, not {}", other.kind())),
        }
    }
}

fn position(index: &Value) -> Result<usize, String> {
    match index {
        Value::Int(i) if *i >= 0 => Ok(*i as usize),
        Value::Int(i) => Err(format!("index {i} is negative")),
        other => Err(format!("an index must be an integer, not {}", other.kind())),
    }
}

fn out_of_range(i: usize, len: usize) -> String {
    format!("index {i} is out of range (length {len})")
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::None => write!(f, "None"),
            Value::Bool(true) => write!(f, "True"),
            Value::Bool(false) => write!(f, "False"),
            Value::Int(v) => write!(f, "{v}"),
            Value::Float(v) => write!(f, "{v}"),
            Value::Str(s) => write!(f, "{s}"),
            Value::List(items) => {
                write!(f, "[")?;
                for (i, v) in items.iter().enumerate() {
                    if i > 0 {
                        write!(f, ", ")?;
                    }
                    write!(f, "{v}")?;
                }
                write!(f, "]")
            }
            Value::Pose(p) => write!(f, "p[{}, {}, {}, {}, {}, {}]", p[0], p[1], p[2], p[3], p[4], p[5]),
            Value::Thread(id) => write!(f, "thread {id}"),
        }
    }
}

pub fn unary(op: UnOp, v: &Value) -> Result<Value, String> {
    match (op, v) {
        (UnOp::Neg, Value::Int(i)) => i.checked_neg().map(Value::Int).ok_or_else(|| "integer overflow".to_string()),
        (UnOp::Neg, Value::Float(x)) => Ok(Value::Float(-x)),
        (UnOp::Not, Value::Bool(b)) => Ok(Value::Bool(!b)),
        (UnOp::Neg, other) => Err(format!("cannot negate {}", other.kind())),
        (UnOp::Not, other) => Err(format!("`not` takes a boolean, not {}", other.kind())),
    }
}

pub fn binary(op: BinOp, a: &Value, b: &Value) -> Result<Value, String> {
    use Value::{Bool, Float, Int};
    let overflow = || "integer overflow".to_string();
    match op {
        BinOp::Add | BinOp::Sub | BinOp::Mul | BinOp::Div | BinOp::Rem => match (a, b) {
            (Int(x), Int(y)) => match op {
                BinOp::Add => x.checked_add(*y).map(Int).ok_or_else(overflow),
                BinOp::Sub => x.checked_sub(*y).map(Int).ok_or_else(overflow),
                BinOp::Mul => x.checked_mul(*y).map(Int).ok_or_else(overflow),
                BinOp::Div if *y == 0 => Err("division by zero".into()),
                BinOp::Div => Ok(Float(*x as f64 / *y as f64)),
                _ if *y == 0 => Err("division by zero".into()),
                _ => x.checked_rem(*y).map(Int).ok_or_else(overflow),
            },
            _ => {
                let (Some(x), Some(y)) = (a.as_f64(), b.as_f64()) else {
                    return Err(format!("cannot apply {op:?} to {} and {}", a.kind(), b.kind()));
                };
                match op {
                    BinOp::Add => Ok(Float(x + y)),
                    BinOp::Sub => Ok(Float(x - y)),
                    BinOp::Mul => Ok(Float(x * y)),
                    _ if y == 0.0 => Err("division by zero".into()),
                    BinOp::Div => Ok(Float(x / y)),
                    _ => Ok(Float(x % y)),
                }
            }
        },
        BinOp::Eq => Ok(Bool(equal(a, b))),
        BinOp::Ne => Ok(Bool(!equal(a, b))),
        BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge => {
            let (Some(x), Some(y)) = (a.as_f64(), b.as_f64()) else {
                return Err(format!("cannot compare {} and {}", a.kind(), b.kind()));
            };
            Ok(Bool(match op {
                BinOp::Lt => x < y,
                BinOp::Le => x <= y,
                BinOp::Gt => x > y,
                _ => x >= y,
            }))
        }
        BinOp::And | BinOp::Or | BinOp::Xor => {
            let (Bool(x), Bool(y)) = (a, b) else {
                return Err(format!("{op:?} takes booleans, not {} and {}", a.kind(), b.kind()));
            };
            Ok(Bool(match op {
                BinOp::And => *x && *y,
                BinOp::Or => *x || *y,
                _ => x != y,
            }))
        }
    }
}

fn equal(a: &Value, b: &Value) -> bool {
    match (a.as_f64(), b.as_f64()) {
        (Some(x), Some(y)) => x == y,
        _ => match (a, b) {
            (Value::List(x), Value::List(y)) => x.len() == y.len() && x.iter().zip(y).all(|(p, q)| equal(p, q)),
            (Value::Pose(x), Value::Pose(y)) => x == y,
            _ => a == b,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arithmetic_follows_the_types() {
        assert_eq!(binary(BinOp::Add, &Value::Int(2), &Value::Int(3)), Ok(Value::Int(5)));
        assert_eq!(binary(BinOp::Div, &Value::Int(5), &Value::Int(2)), Ok(Value::Float(2.5)));
        assert_eq!(binary(BinOp::Mul, &Value::Int(2), &Value::Float(0.5)), Ok(Value::Float(1.0)));
        assert_eq!(binary(BinOp::Rem, &Value::Int(7), &Value::Int(3)), Ok(Value::Int(1)));
        assert!(binary(BinOp::Div, &Value::Int(1), &Value::Int(0)).unwrap_err().contains("division by zero"));
        assert!(binary(BinOp::Add, &Value::Int(i64::MAX), &Value::Int(1)).unwrap_err().contains("overflow"));
        assert!(binary(BinOp::Add, &Value::Str("a".into()), &Value::Int(1)).is_err());
        assert_eq!(binary(BinOp::Eq, &Value::Int(1), &Value::Float(1.0)), Ok(Value::Bool(true)));
        assert_eq!(binary(BinOp::Lt, &Value::Float(0.5), &Value::Int(1)), Ok(Value::Bool(true)));
        assert!(binary(BinOp::And, &Value::Int(1), &Value::Bool(true)).is_err());
    }

    #[test]
    fn lists_and_poses_are_indexed_and_assigned() {
        let mut q = Value::list_of(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(q.index(&Value::Int(2)), Ok(Value::Float(2.0)));
        q.set_at(&[Value::Int(2)], Value::Int(7)).unwrap();
        assert_eq!(q.as_six(), Some([0.0, 1.0, 7.0, 3.0, 4.0, 5.0]));
        assert!(q.index(&Value::Int(6)).unwrap_err().contains("out of range"));
        assert!(q.index(&Value::Int(-1)).unwrap_err().contains("negative"));
        let mut p = Value::Pose([0.0; 6]);
        p.set_at(&[Value::Int(5)], Value::Float(0.5)).unwrap();
        assert_eq!(p.to_string(), "p[0, 0, 0, 0, 0, 0.5]");
        assert!(p.set_at(&[Value::Int(0)], Value::Str("x".into())).is_err());
    }
}
