//! A YAML document as a tree of values that each remember where they were written.
//!
//! serde stops at the first error, so deserialising straight into the graph types could report
//! only one problem per file. Instead the file is read once into this generic tree (every
//! scalar, sequence, mapping and mapping key carries its line and column, taken from
//! `serde_saphyr::Spanned`), and the validator walks the tree collecting every problem.
//!
//! Duplicate mapping keys are passed through (`DuplicateKeyPolicy::PassThrough`) rather than
//! rejected by the parser, so that the validator can report them with the positions of both
//! keys, alongside every other problem in the file.

use std::fmt;

use serde::de::{self, Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_saphyr::{DuplicateKeyPolicy, Location, MessageFormatter, Spanned};

/// Where a value starts in the file: 1-based line and column (in characters), and its length
/// in characters (0 when unknown, e.g. for mappings).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Position {
    pub line: u32,
    pub column: u32,
    pub len: u32,
}

impl Position {
    fn from_location(location: &Location) -> Position {
        let span = location.span();
        let len = if span == serde_saphyr::Span::UNKNOWN { 0 } else { span.len() };
        Position {
            line: u32::try_from(location.line()).unwrap_or(u32::MAX),
            column: u32::try_from(location.column()).unwrap_or(u32::MAX),
            len: u32::try_from(len).unwrap_or(0),
        }
    }
}

/// A value read out of the tree (a node id, an operator name, a restart policy) and where it
/// was written, so that later passes can still point at it.
#[derive(Clone, Debug, PartialEq)]
pub struct Located<T> {
    pub value: T,
    pub pos: Position,
}

/// One YAML value with its position.
#[derive(Clone, Debug, PartialEq)]
pub struct YamlNode {
    pub value: YamlValue,
    pub pos: Position,
}

/// The shape of a YAML value after the YAML 1.2 core schema resolved plain scalars.
#[derive(Clone, Debug, PartialEq)]
pub enum YamlValue {
    Null,
    Bool(bool),
    Int(i64),
    /// Floats, and integers too large for `i64`.
    Float(f64),
    String(String),
    Seq(Vec<YamlNode>),
    /// Entries in file order; duplicate keys are kept (see the module doc).
    Map(Vec<(YamlNode, YamlNode)>),
}

impl YamlValue {
    /// How a message names this kind of value (`expected a mapping, found a string`).
    pub fn kind_name(&self) -> &'static str {
        match self {
            YamlValue::Null => "nothing (null)",
            YamlValue::Bool(_) => "a boolean",
            YamlValue::Int(_) => "an integer",
            YamlValue::Float(_) => "a number",
            YamlValue::String(_) => "a string",
            YamlValue::Seq(_) => "a list",
            YamlValue::Map(_) => "a mapping",
        }
    }
}

impl YamlNode {
    /// A number as a message quotes it (`-1`, `2.5`, `1e300`), or the kind of anything else.
    pub fn shown(&self) -> String {
        match &self.value {
            YamlValue::Int(v) => v.to_string(),
            YamlValue::Float(v) => cellflow_api::ParamValue::Float(*v).to_string(),
            other => other.kind_name().to_string(),
        }
    }

    pub fn as_str(&self) -> Option<&str> {
        match &self.value {
            YamlValue::String(s) => Some(s),
            _ => None,
        }
    }

    pub fn as_map(&self) -> Option<&[(YamlNode, YamlNode)]> {
        match &self.value {
            YamlValue::Map(entries) => Some(entries),
            _ => None,
        }
    }

    /// The text of a scalar as a mapping key would be compared: strings as they are, numbers and
    /// booleans as written by YAML's core schema. `None` for collections and null.
    pub fn key_text(&self) -> Option<String> {
        match &self.value {
            YamlValue::String(s) => Some(s.clone()),
            YamlValue::Int(v) => Some(v.to_string()),
            YamlValue::Float(v) => Some(v.to_string()),
            YamlValue::Bool(v) => Some(v.to_string()),
            YamlValue::Null | YamlValue::Seq(_) | YamlValue::Map(_) => None,
        }
    }
}

/// A YAML syntax error (or a document the parser refused), with its position when known.
#[derive(Clone, Debug, PartialEq)]
pub struct YamlSyntaxError {
    pub message: String,
    pub pos: Option<Position>,
}

/// Parses `text` into a tree. An empty document is `Null`.
pub fn parse(text: &str) -> Result<YamlNode, YamlSyntaxError> {
    // YAML 1.2 core booleans only: `op: y` or `on: no` stay strings, as most YAML tools read them.
    let options = serde_saphyr::options! {
        duplicate_keys: DuplicateKeyPolicy::PassThrough,
        strict_booleans: true,
    };
    let parsed: Result<Option<YamlNode>, serde_saphyr::Error> = serde_saphyr::from_str_with_options(text, options);
    match parsed {
        Ok(Some(node)) => Ok(node),
        Ok(None) => Ok(YamlNode { value: YamlValue::Null, pos: Position { line: 1, column: 1, len: 0 } }),
        Err(err) => {
            let message = serde_saphyr::UserMessageFormatter.format_message(&err).into_owned();
            let pos = err.location().filter(|l| l.line() > 0).map(|l| Position::from_location(&l));
            Err(YamlSyntaxError { message, pos })
        }
    }
}

impl<'de> Deserialize<'de> for YamlNode {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let spanned = Spanned::<YamlValue>::deserialize(deserializer)?;
        Ok(YamlNode { value: spanned.value, pos: Position::from_location(&spanned.referenced) })
    }
}

impl<'de> Deserialize<'de> for YamlValue {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_any(YamlValueVisitor)
    }
}

struct YamlValueVisitor;

impl<'de> Visitor<'de> for YamlValueVisitor {
    type Value = YamlValue;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("any YAML value")
    }

    fn visit_bool<E: de::Error>(self, v: bool) -> Result<YamlValue, E> {
        Ok(YamlValue::Bool(v))
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<YamlValue, E> {
        Ok(YamlValue::Int(v))
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<YamlValue, E> {
        Ok(i64::try_from(v).map(YamlValue::Int).unwrap_or(YamlValue::Float(v as f64)))
    }
    fn visit_i128<E: de::Error>(self, v: i128) -> Result<YamlValue, E> {
        Ok(i64::try_from(v).map(YamlValue::Int).unwrap_or(YamlValue::Float(v as f64)))
    }
    fn visit_u128<E: de::Error>(self, v: u128) -> Result<YamlValue, E> {
        Ok(i64::try_from(v).map(YamlValue::Int).unwrap_or(YamlValue::Float(v as f64)))
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<YamlValue, E> {
        Ok(YamlValue::Float(v))
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<YamlValue, E> {
        Ok(YamlValue::String(v.to_string()))
    }
    fn visit_string<E: de::Error>(self, v: String) -> Result<YamlValue, E> {
        Ok(YamlValue::String(v))
    }
    fn visit_unit<E: de::Error>(self) -> Result<YamlValue, E> {
        Ok(YamlValue::Null)
    }
    fn visit_none<E: de::Error>(self) -> Result<YamlValue, E> {
        Ok(YamlValue::Null)
    }
    fn visit_some<D: Deserializer<'de>>(self, deserializer: D) -> Result<YamlValue, D::Error> {
        YamlValue::deserialize(deserializer)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<YamlValue, A::Error> {
        let mut items = Vec::new();
        while let Some(item) = seq.next_element::<YamlNode>()? {
            items.push(item);
        }
        Ok(YamlValue::Seq(items))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<YamlValue, A::Error> {
        let mut entries = Vec::new();
        while let Some(key) = map.next_key::<YamlNode>()? {
            let value = map.next_value::<YamlNode>()?;
            entries.push((key, value));
        }
        Ok(YamlValue::Map(entries))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(node: &YamlNode) -> &[(YamlNode, YamlNode)] {
        node.as_map().expect("a mapping")
    }

    #[test]
    fn scalars_keep_line_column_and_length() {
        let tree = parse("graph: x\nnodes:\n  cam:\n    params: { fps: 15, path: \"d\", f: 1.5, on: true }\n").unwrap();
        let top = map(&tree);
        assert_eq!(top[0].0.pos, Position { line: 1, column: 1, len: 5 });
        let cam = &map(&top[1].1)[0];
        assert_eq!(cam.0.as_str(), Some("cam"));
        assert_eq!((cam.0.pos.line, cam.0.pos.column), (3, 3));
        let params = map(&map(&cam.1)[0].1);
        assert_eq!(params[0].1, YamlNode { value: YamlValue::Int(15), pos: Position { line: 4, column: 20, len: 2 } });
        // A quoted scalar's span includes its quotes.
        assert_eq!(params[1].1.value, YamlValue::String("d".into()));
        assert_eq!(params[1].1.pos, Position { line: 4, column: 30, len: 3 });
        assert_eq!(params[2].1.value, YamlValue::Float(1.5));
        assert_eq!(params[3].0.as_str(), Some("on"));
        assert_eq!(params[3].1.value, YamlValue::Bool(true));
    }

    #[test]
    fn yaml_1_1_booleans_stay_strings() {
        let tree = parse("op: y\nb: no\n").unwrap();
        assert_eq!(map(&tree)[0].1.value, YamlValue::String("y".into()));
        assert_eq!(map(&tree)[1].1.value, YamlValue::String("no".into()));
    }

    #[test]
    fn duplicate_keys_are_passed_through_with_positions() {
        let tree = parse("a: 1\na: 2\n").unwrap();
        let entries = map(&tree);
        assert_eq!(entries.len(), 2);
        assert_eq!(entries[1].0.pos.line, 2);
        assert_eq!(entries[1].1.value, YamlValue::Int(2));
    }

    #[test]
    fn syntax_errors_have_a_position() {
        let err = parse("a: 1\n  b: 2\n").unwrap_err();
        assert_eq!(err.pos.map(|p| (p.line, p.column)), Some((2, 4)));
        assert!(!err.message.is_empty());
    }

    #[test]
    fn empty_document_is_null() {
        assert_eq!(parse("").unwrap().value, YamlValue::Null);
        assert_eq!(parse("# only a comment\n").unwrap().value, YamlValue::Null);
    }
}
