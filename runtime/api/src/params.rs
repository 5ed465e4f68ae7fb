use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use serde::Serialize;

use crate::ParamError;

/// A parameter value after the engine checked it against the operator's [`crate::ParamSpec`].
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum ParamValue {
    Bool(bool),
    Int(i64),
    Float(f64),
    String(String),
    /// A YAML sequence: the list parameter types ([`crate::ParamType::FloatList`], ...).
    List(Vec<ParamValue>),
}

impl ParamValue {
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            ParamValue::Int(v) => Some(*v as f64),
            ParamValue::Float(v) => Some(*v),
            _ => None,
        }
    }

    pub fn type_name(&self) -> &'static str {
        match self {
            ParamValue::Bool(_) => "a boolean",
            ParamValue::Int(_) => "an integer",
            ParamValue::Float(_) => "a number",
            ParamValue::String(_) => "a string",
            ParamValue::List(_) => "a list",
        }
    }
}

impl std::fmt::Display for ParamValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ParamValue::Bool(v) => write!(f, "{v}"),
            ParamValue::Int(v) => write!(f, "{v}"),
            // Exponent form for the very large and very small, so `1e300` does not print as 301 digits.
            ParamValue::Float(v) if *v != 0.0 && v.is_finite() && !(1e-5..1e16).contains(&v.abs()) => {
                write!(f, "{v:e}")
            }
            ParamValue::Float(v) => write!(f, "{v}"),
            ParamValue::String(v) => write!(f, "{v:?}"),
            ParamValue::List(items) => {
                write!(f, "[")?;
                for (i, item) in items.iter().enumerate() {
                    if i > 0 {
                        write!(f, ", ")?;
                    }
                    write!(f, "{item}")?;
                }
                write!(f, "]")
            }
        }
    }
}

impl From<bool> for ParamValue {
    fn from(v: bool) -> Self {
        ParamValue::Bool(v)
    }
}
impl From<i64> for ParamValue {
    fn from(v: i64) -> Self {
        ParamValue::Int(v)
    }
}
impl From<f64> for ParamValue {
    fn from(v: f64) -> Self {
        ParamValue::Float(v)
    }
}
impl From<&str> for ParamValue {
    fn from(v: &str) -> Self {
        ParamValue::String(v.to_string())
    }
}
impl From<&[f64]> for ParamValue {
    fn from(v: &[f64]) -> Self {
        ParamValue::List(v.iter().map(|x| ParamValue::Float(*x)).collect())
    }
}
impl<const N: usize> From<[f64; N]> for ParamValue {
    fn from(v: [f64; N]) -> Self {
        ParamValue::from(&v[..])
    }
}
impl From<Vec<f64>> for ParamValue {
    fn from(v: Vec<f64>) -> Self {
        ParamValue::from(&v[..])
    }
}
impl From<&[&str]> for ParamValue {
    fn from(v: &[&str]) -> Self {
        ParamValue::List(v.iter().map(|s| ParamValue::from(*s)).collect())
    }
}
impl<const N: usize> From<[&str; N]> for ParamValue {
    fn from(v: [&str; N]) -> Self {
        ParamValue::from(&v[..])
    }
}
impl From<Vec<Vec<f64>>> for ParamValue {
    fn from(rows: Vec<Vec<f64>>) -> Self {
        ParamValue::List(rows.iter().map(|r| ParamValue::from(&r[..])).collect())
    }
}
impl From<Vec<Vec<&str>>> for ParamValue {
    fn from(rows: Vec<Vec<&str>>) -> ParamValue {
        ParamValue::List(rows.into_iter().map(|row| ParamValue::from(row.as_slice())).collect())
    }
}

impl From<Vec<ParamValue>> for ParamValue {
    fn from(items: Vec<ParamValue>) -> Self {
        ParamValue::List(items)
    }
}

/// The parameters of one node: every declared parameter, with defaults filled in and types
/// checked by the engine, so the typed getters fail only on an operator's own mistake.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Params {
    values: BTreeMap<String, ParamValue>,
}

impl Params {
    pub fn new() -> Params {
        Params::default()
    }

    pub fn set(&mut self, name: impl Into<String>, value: impl Into<ParamValue>) -> &mut Params {
        self.values.insert(name.into(), value.into());
        self
    }

    pub fn with(mut self, name: impl Into<String>, value: impl Into<ParamValue>) -> Params {
        self.set(name, value);
        self
    }

    pub fn get(&self, name: &str) -> Option<&ParamValue> {
        self.values.get(name)
    }

    pub fn iter(&self) -> impl Iterator<Item = (&str, &ParamValue)> {
        self.values.iter().map(|(k, v)| (k.as_str(), v))
    }

    fn require(&self, name: &str) -> Result<&ParamValue, ParamError> {
        self.values.get(name).ok_or_else(|| ParamError::Missing(name.to_string()))
    }

    fn wrong(name: &str, expected: &'static str, found: &ParamValue) -> ParamError {
        ParamError::WrongType { name: name.to_string(), expected, found: found.type_name().to_string() }
    }

    pub fn bool(&self, name: &str) -> Result<bool, ParamError> {
        match self.require(name)? {
            ParamValue::Bool(v) => Ok(*v),
            other => Err(Params::wrong(name, "a boolean", other)),
        }
    }

    pub fn i64(&self, name: &str) -> Result<i64, ParamError> {
        match self.require(name)? {
            ParamValue::Int(v) => Ok(*v),
            other => Err(Params::wrong(name, "an integer", other)),
        }
    }

    /// A non-negative integer as `usize`.
    pub fn usize(&self, name: &str) -> Result<usize, ParamError> {
        let v = self.i64(name)?;
        usize::try_from(v)
            .map_err(|_| ParamError::Invalid { name: name.to_string(), reason: format!("{v} is negative") })
    }

    /// A number; integers are accepted too.
    pub fn f64(&self, name: &str) -> Result<f64, ParamError> {
        let v = self.require(name)?;
        v.as_f64().ok_or_else(|| Params::wrong(name, "a number", v))
    }

    /// The period of a rate in hertz (`fps`, `publish_hz`): `None` for 0 (not paced), an error
    /// for a rate so low that its period does not fit a `Duration` (1e-300 frames per second).
    pub fn rate_period(&self, name: &str) -> Result<Option<Duration>, ParamError> {
        let hz = self.f64(name)?;
        if hz == 0.0 {
            return Ok(None);
        }
        let invalid = |reason: String| ParamError::Invalid { name: name.to_string(), reason };
        if !(hz.is_finite() && hz > 0.0) {
            return Err(invalid(format!("{hz} is not a rate (a finite number >= 0)")));
        }
        Duration::try_from_secs_f64(1.0 / hz).map(Some).map_err(|_| {
            invalid(format!("{} Hz is too slow: its period does not fit in a duration", ParamValue::Float(hz)))
        })
    }

    pub fn str(&self, name: &str) -> Result<&str, ParamError> {
        match self.require(name)? {
            ParamValue::String(v) => Ok(v),
            other => Err(Params::wrong(name, "a string", other)),
        }
    }

    /// An optional string: absent or empty both mean "not set".
    pub fn opt_str(&self, name: &str) -> Option<&str> {
        match self.values.get(name) {
            Some(ParamValue::String(s)) if !s.is_empty() => Some(s),
            _ => None,
        }
    }

    /// A path (already resolved by the engine).
    pub fn path(&self, name: &str) -> Result<PathBuf, ParamError> {
        self.str(name).map(PathBuf::from)
    }

    /// An optional path: absent or empty both mean "not set".
    pub fn opt_path(&self, name: &str) -> Option<PathBuf> {
        self.opt_str(name).map(PathBuf::from)
    }

    fn list(&self, name: &str) -> Result<&[ParamValue], ParamError> {
        match self.require(name)? {
            ParamValue::List(items) => Ok(items),
            other => Err(Params::wrong(name, "a list", other)),
        }
    }

    fn numbers_of(name: &str, items: &[ParamValue]) -> Result<Vec<f64>, ParamError> {
        items
            .iter()
            .enumerate()
            .map(|(i, v)| {
                v.as_f64().ok_or_else(|| ParamError::Invalid {
                    name: name.to_string(),
                    reason: format!("element {i} is {}, not a number", v.type_name()),
                })
            })
            .collect()
    }

    /// A list of numbers ([`crate::ParamType::FloatList`] or [`crate::ParamType::Pose`]).
    pub fn f64_list(&self, name: &str) -> Result<Vec<f64>, ParamError> {
        Params::numbers_of(name, self.list(name)?)
    }

    /// A list of exactly `N` numbers (joints, a vector, a box, a pose).
    pub fn f64_array<const N: usize>(&self, name: &str) -> Result<[f64; N], ParamError> {
        let values = self.f64_list(name)?;
        let n = values.len();
        values
            .try_into()
            .map_err(|_| ParamError::Invalid { name: name.to_string(), reason: format!("{n} numbers, expected {N}") })
    }

    /// A list of strings ([`crate::ParamType::StringList`]).
    pub fn str_list(&self, name: &str) -> Result<Vec<String>, ParamError> {
        self.list(name)?
            .iter()
            .enumerate()
            .map(|(i, v)| match v {
                ParamValue::String(s) => Ok(s.clone()),
                other => Err(ParamError::Invalid {
                    name: name.to_string(),
                    reason: format!("element {i} is {}, not a string", other.type_name()),
                }),
            })
            .collect()
    }

    /// Rows of strings ([`crate::ParamType::StringRows`]).
    pub fn str_rows(&self, name: &str) -> Result<Vec<Vec<String>>, ParamError> {
        let invalid = |reason: String| ParamError::Invalid { name: name.to_string(), reason };
        let mut rows = Vec::new();
        for (i, row) in self.list(name)?.iter().enumerate() {
            let ParamValue::List(cells) = row else {
                return Err(invalid(format!("row {i} is {}, not a list", row.type_name())));
            };
            let mut words = Vec::new();
            for (j, cell) in cells.iter().enumerate() {
                match cell {
                    ParamValue::String(s) => words.push(s.clone()),
                    other => {
                        return Err(invalid(format!("row {i}: element {j} is {}, not a string", other.type_name())));
                    }
                }
            }
            rows.push(words);
        }
        Ok(rows)
    }

    /// Rows of numbers ([`crate::ParamType::FloatRows`]).
    pub fn f64_rows(&self, name: &str) -> Result<Vec<Vec<f64>>, ParamError> {
        self.list(name)?
            .iter()
            .enumerate()
            .map(|(i, row)| match row {
                ParamValue::List(cells) => Params::numbers_of(name, cells),
                other => Err(ParamError::Invalid {
                    name: name.to_string(),
                    reason: format!("row {i} is {}, not a list", other.type_name()),
                }),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn list_getters_read_what_the_from_impls_wrote() {
        let params = Params::new()
            .with("joints", [0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
            .with("classes", ["floor", "wall"])
            .with("capsules", vec![vec![0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.01]])
            .with("fps", 30.0);
        assert_eq!(params.f64_array::<6>("joints").unwrap()[1], -1.57);
        assert_eq!(params.str_list("classes").unwrap(), vec!["floor".to_string(), "wall".to_string()]);
        assert_eq!(params.f64_rows("capsules").unwrap()[0].len(), 7);
        assert!(matches!(params.f64_array::<3>("joints"), Err(ParamError::Invalid { .. })));
        assert!(matches!(params.f64_list("fps"), Err(ParamError::WrongType { .. })));
        let groups = Params::new().with("synonyms", vec![vec!["table", "desk"], vec!["cabinet", "cupboard"]]);
        assert_eq!(groups.str_rows("synonyms").unwrap()[1], vec!["cabinet".to_string(), "cupboard".to_string()]);
        let spec =
            crate::ParamType::StringRows { rows: crate::ListLen::any(), columns: crate::ListLen { min: 2, max: None } };
        assert!(spec.check_range(groups.get("synonyms").unwrap()).is_ok());
        let short = Params::new().with("synonyms", vec![vec!["table"]]);
        assert!(spec.check_range(short.get("synonyms").unwrap()).unwrap_err().contains("row 0"));
        assert_eq!(params.get("joints").unwrap().to_string(), "[0, -1.57, 1.57, -1.57, -1.57, 0]");
        assert_eq!(ParamValue::Float(1e300).to_string(), "1e300");
        let rates = Params::new().with("fps", 0.0).with("hz", 4i64).with("slow", 1e-300);
        assert_eq!(rates.rate_period("fps"), Ok(None));
        assert_eq!(rates.rate_period("hz"), Ok(Some(Duration::from_millis(250))));
        assert!(matches!(rates.rate_period("slow"), Err(ParamError::Invalid { .. })));
        assert_eq!(ParamValue::Float(-2.5e-300).to_string(), "-2.5e-300");
        assert_eq!(ParamValue::Float(0.0001).to_string(), "0.0001");
    }
}
