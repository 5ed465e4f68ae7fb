use serde::Serialize;

use crate::ParamValue;

/// Whether an operator drives itself (source), reacts to inputs and emits (transform), or only
/// consumes (sink).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum OperatorKind {
    Source,
    Transform,
    Sink,
}

/// The type a port carries, by stable message type name.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PortType {
    /// Exactly this message type (`cellflow/Image`, `cellflow/SemanticMap`, ...).
    Named(&'static str),
    /// Any message type (inputs only: printers, writers, recorders).
    Any,
    /// The type of whatever is wired to the named input (outputs only: pass-through operators).
    SameAs(&'static str),
}

impl PortType {
    pub fn describe(&self) -> String {
        match self {
            PortType::Named(n) => (*n).to_string(),
            PortType::Any => "any".to_string(),
            PortType::SameAs(input) => format!("same as input `{input}`"),
        }
    }
}

/// What a full input queue does with a new message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum QueuePolicy {
    /// Discard the oldest queued message to make room (sensor streams: fresh beats complete).
    DropOldest,
    /// Make the producer wait (commands, files: nothing may be lost).
    Block,
}

impl QueuePolicy {
    pub fn name(self) -> &'static str {
        match self {
            QueuePolicy::DropOldest => "drop-oldest",
            QueuePolicy::Block => "block",
        }
    }

    pub fn parse(s: &str) -> Option<QueuePolicy> {
        match s {
            "drop-oldest" => Some(QueuePolicy::DropOldest),
            "block" => Some(QueuePolicy::Block),
            _ => None,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct PortSpec {
    pub name: &'static str,
    #[serde(rename = "type")]
    pub ty: PortType,
    pub required: bool,
    pub doc: &'static str,
    /// Queue depth used when the graph file does not say.
    pub default_queue: usize,
    pub default_policy: QueuePolicy,
}

impl PortSpec {
    /// A required input or an output of type `ty`, queue 4, `block`.
    pub fn new(name: &'static str, ty: PortType, doc: &'static str) -> PortSpec {
        PortSpec { name, ty, required: true, doc, default_queue: 4, default_policy: QueuePolicy::Block }
    }
    pub fn optional(mut self) -> PortSpec {
        self.required = false;
        self
    }
    pub fn queue(mut self, depth: usize, policy: QueuePolicy) -> PortSpec {
        self.default_queue = depth;
        self.default_policy = policy;
        self
    }
}

/// How many elements a list parameter takes: `min..=max` (`max: None` is unbounded).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct ListLen {
    pub min: usize,
    pub max: Option<usize>,
}

impl ListLen {
    /// Exactly `n` elements (joints, a vector, a box).
    pub const fn exactly(n: usize) -> ListLen {
        ListLen { min: n, max: Some(n) }
    }
    /// `min..=max` elements.
    pub const fn between(min: usize, max: usize) -> ListLen {
        ListLen { min, max: Some(max) }
    }
    /// Any number of elements, including none.
    pub const fn any() -> ListLen {
        ListLen { min: 0, max: None }
    }

    pub fn contains(&self, n: usize) -> bool {
        n >= self.min && self.max.is_none_or(|m| n <= m)
    }

    /// `6 numbers`, `1 to 4 strings`, `at least 1 row`, or just `rows` when any number will
    /// do; `what` is the plural.
    pub fn describe(&self, what: &str) -> String {
        let counted = |n: usize| if n == 1 { what.strip_suffix('s').unwrap_or(what) } else { what };
        match (self.min, self.max) {
            (a, Some(b)) if a == b => format!("{a} {}", counted(a)),
            (0, None) => what.to_string(),
            (a, None) => format!("at least {a} {}", counted(a)),
            (a, Some(b)) => format!("{a} to {b} {what}"),
        }
    }
}

/// How a pose parameter is written, as a YAML sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseConvention {
    /// `[x, y, z, qx, qy, qz, qw]`: metres and a unit quaternion (ROS order, w last).
    XyzQuaternion,
    /// `[x, y, z, rx, ry, rz]`: metres and a rotation vector in radians (URScript's `p[...]`).
    XyzRotationVector,
}

impl PoseConvention {
    pub fn len(self) -> usize {
        match self {
            PoseConvention::XyzQuaternion => 7,
            PoseConvention::XyzRotationVector => 6,
        }
    }
    pub fn is_empty(self) -> bool {
        false
    }
    pub fn describe(self) -> &'static str {
        match self {
            PoseConvention::XyzQuaternion => "[x, y, z, qx, qy, qz, qw] (m, unit quaternion)",
            PoseConvention::XyzRotationVector => "[x, y, z, rx, ry, rz] (m, rotation vector in rad)",
        }
    }
}

/// How far a written quaternion may be from unit length before it is refused (a typo, not
/// rounding: `0.7071067811865476` twice is within 1e-15).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// The type of a parameter, with its allowed range where it has one.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case", tag = "kind", content = "allowed")]
pub enum ParamType {
    Bool,
    Int {
        min: Option<i64>,
        max: Option<i64>,
    },
    Float {
        min: Option<f64>,
        max: Option<f64>,
    },
    String,
    /// A file or folder; relative values are resolved by the engine (see `docs/decisions.md`).
    Path,
    /// One of a fixed set of words.
    Choice(&'static [&'static str]),
    /// A YAML sequence of numbers, each finite and within `min..=max` (joints, a box, a vector).
    FloatList {
        len: ListLen,
        min: Option<f64>,
        max: Option<f64>,
    },
    /// A YAML sequence of non-empty strings (class names, topics).
    StringList {
        len: ListLen,
    },
    /// A YAML sequence of rows, each a sequence of exactly `columns` numbers within
    /// `min..=max` (capsules: `[ax, ay, az, bx, by, bz, radius]` each).
    FloatRows {
        columns: usize,
        rows: ListLen,
        min: Option<f64>,
        max: Option<f64>,
    },
    /// Rows of non-empty strings, each row `columns` long: groups of words, e.g. synonym groups
    /// `[[table, desk, workbench], [cabinet, cupboard]]` (YAML: a sequence of sequences).
    StringRows {
        rows: ListLen,
        columns: ListLen,
    },
    /// A rigid pose as a YAML sequence in the named convention; quaternions must be unit
    /// length within [`QUATERNION_NORM_TOLERANCE`].
    Pose(PoseConvention),
}

impl ParamType {
    pub fn name(&self) -> &'static str {
        match self {
            ParamType::Bool => "a boolean",
            ParamType::Int { .. } => "an integer",
            ParamType::Float { .. } => "a number",
            ParamType::String => "a string",
            ParamType::Path => "a path",
            ParamType::Choice(_) => "one of a set of words",
            ParamType::FloatList { .. } => "a list of numbers",
            ParamType::StringList { .. } => "a list of strings",
            ParamType::FloatRows { .. } => "a list of rows of numbers",
            ParamType::StringRows { .. } => "a list of rows of strings",
            ParamType::Pose(_) => "a pose",
        }
    }

    /// Checks ranges, lengths and choices; the value's variant is assumed to match already
    /// (a list of the right element kinds for the list types).
    pub fn check_range(&self, value: &ParamValue) -> Result<(), String> {
        match (self, value) {
            (ParamType::Int { min, max }, ParamValue::Int(v))
                if min.is_some_and(|m| *v < m) || max.is_some_and(|m| *v > m) =>
            {
                return Err(format!("{v} is outside {}", range_text(min.map(|x| x as f64), max.map(|x| x as f64))));
            }
            (ParamType::Float { min, max }, v) => check_number(v, *min, *max)?,
            (ParamType::Choice(choices), ParamValue::String(s)) if !choices.contains(&s.as_str()) => {
                return Err(format!("`{s}` is not one of {}", choices.join(", ")));
            }
            (ParamType::FloatList { len, min, max }, ParamValue::List(items)) => {
                check_len(*len, items.len(), "numbers")?;
                check_elements(items, *min, *max)?;
            }
            (ParamType::StringList { len }, ParamValue::List(items)) => {
                check_len(*len, items.len(), "strings")?;
                for (i, item) in items.iter().enumerate() {
                    match item {
                        ParamValue::String(s) if !s.trim().is_empty() => {}
                        ParamValue::String(_) => return Err(format!("element {i} is empty")),
                        other => return Err(format!("element {i} is {}, not a string", other.type_name())),
                    }
                }
            }
            (ParamType::FloatRows { columns, rows, min, max }, ParamValue::List(items)) => {
                check_len(*rows, items.len(), "rows")?;
                for (i, row) in items.iter().enumerate() {
                    let ParamValue::List(cells) = row else {
                        return Err(format!("row {i} is {}, not a list of {columns} numbers", row.type_name()));
                    };
                    if cells.len() != *columns {
                        return Err(format!("row {i} has {} numbers, not {columns}", cells.len()));
                    }
                    check_elements(cells, *min, *max).map_err(|e| format!("row {i}: {e}"))?;
                }
            }
            (ParamType::StringRows { rows, columns }, ParamValue::List(items)) => {
                check_len(*rows, items.len(), "rows")?;
                for (i, row) in items.iter().enumerate() {
                    let ParamValue::List(cells) = row else {
                        return Err(format!("row {i} is {}, not a list of strings", row.type_name()));
                    };
                    check_len(*columns, cells.len(), "strings").map_err(|e| format!("row {i}: {e}"))?;
                    for (j, cell) in cells.iter().enumerate() {
                        match cell {
                            ParamValue::String(s) if !s.trim().is_empty() => {}
                            ParamValue::String(_) => return Err(format!("row {i}: element {j} is empty")),
                            other => {
                                return Err(format!("row {i}: element {j} is {}, not a string", other.type_name()));
                            }
                        }
                    }
                }
            }
            (ParamType::Pose(convention), ParamValue::List(items)) => {
                if items.len() != convention.len() {
                    return Err(format!("{} numbers, a pose here is {}", items.len(), convention.describe()));
                }
                check_elements(items, None, None)?;
                if *convention == PoseConvention::XyzQuaternion {
                    let norm = items[3..].iter().filter_map(ParamValue::as_f64).map(|q| q * q).sum::<f64>().sqrt();
                    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
                        return Err(format!("the quaternion has length {norm}, not 1"));
                    }
                }
            }
            (
                ParamType::FloatList { .. }
                | ParamType::StringList { .. }
                | ParamType::FloatRows { .. }
                | ParamType::StringRows { .. }
                | ParamType::Pose(_),
                other,
            ) => {
                return Err(format!("{} is not a list", other.type_name()));
            }
            _ => {}
        }
        Ok(())
    }
}

fn check_number(v: &ParamValue, min: Option<f64>, max: Option<f64>) -> Result<(), String> {
    let Some(x) = v.as_f64() else {
        return Err(format!("{} is not a number", v.type_name()));
    };
    if !x.is_finite() {
        return Err(format!("{x} is not a finite number"));
    }
    if min.is_some_and(|m| x < m) || max.is_some_and(|m| x > m) {
        return Err(format!("{} is outside {}", ParamValue::Float(x), range_text(min, max)));
    }
    Ok(())
}

fn check_len(len: ListLen, n: usize, what: &str) -> Result<(), String> {
    if len.contains(n) { Ok(()) } else { Err(format!("{n} {what}, expected {}", len.describe(what))) }
}

fn check_elements(items: &[ParamValue], min: Option<f64>, max: Option<f64>) -> Result<(), String> {
    for (i, item) in items.iter().enumerate() {
        check_number(item, min, max).map_err(|e| format!("element {i}: {e}"))?;
    }
    Ok(())
}

fn range_text(min: Option<f64>, max: Option<f64>) -> String {
    match (min, max) {
        (Some(a), Some(b)) => format!("the range {a}..={b}"),
        (Some(a), None) => format!("the range >= {a}"),
        (None, Some(b)) => format!("the range <= {b}"),
        (None, None) => "the finite numbers".into(),
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct ParamSpec {
    pub name: &'static str,
    #[serde(rename = "type")]
    pub ty: ParamType,
    /// `None` means the parameter is required.
    pub default: Option<ParamValue>,
    pub doc: &'static str,
}

impl ParamSpec {
    pub fn required(name: &'static str, ty: ParamType, doc: &'static str) -> ParamSpec {
        ParamSpec { name, ty, default: None, doc }
    }
    pub fn with_default(
        name: &'static str,
        ty: ParamType,
        default: impl Into<ParamValue>,
        doc: &'static str,
    ) -> ParamSpec {
        ParamSpec { name, ty, default: Some(default.into()), doc }
    }
    pub fn is_required(&self) -> bool {
        self.default.is_none()
    }
}

/// Everything the engine and `cellflow ops` know about an operator before it runs.
#[derive(Clone, Debug, Serialize)]
pub struct OperatorSpec {
    /// `family/name`, as graph files write it (`camera/replay`).
    pub name: &'static str,
    pub kind: OperatorKind,
    /// One line.
    pub summary: &'static str,
    pub inputs: Vec<PortSpec>,
    pub outputs: Vec<PortSpec>,
    pub params: Vec<ParamSpec>,
    /// When set, the operator takes inputs of any name (e.g. `io/write-files`), of this type.
    pub variadic_inputs: Option<PortType>,
    /// When set, the graph file declares the outputs (`outputs: { NAME: TYPE }`), e.g. a replay
    /// of whatever a recording holds; [`OperatorSpec::outputs`] is then empty.
    pub variadic_outputs: bool,
    /// The source file that declares the operator, relative to the workspace root
    /// (`operators/recon/src/ops/tsdf.rs`): where `cellflow ops NAME` sends a reader.
    pub source: &'static str,
}

impl OperatorSpec {
    /// The caller's file becomes [`OperatorSpec::source`], so the operator's own `spec()` names
    /// where it lives without anyone writing the path down.
    #[track_caller]
    pub fn new(name: &'static str, kind: OperatorKind, summary: &'static str) -> OperatorSpec {
        let source = std::panic::Location::caller().file();
        OperatorSpec {
            name,
            kind,
            summary,
            inputs: vec![],
            outputs: vec![],
            params: vec![],
            variadic_inputs: None,
            variadic_outputs: false,
            source,
        }
    }
    pub fn input(mut self, port: PortSpec) -> OperatorSpec {
        self.inputs.push(port);
        self
    }
    pub fn output(mut self, port: PortSpec) -> OperatorSpec {
        self.outputs.push(port);
        self
    }
    pub fn param(mut self, param: ParamSpec) -> OperatorSpec {
        self.params.push(param);
        self
    }
    /// Accept inputs of any name, each of type `ty`.
    pub fn variadic_inputs(mut self, ty: PortType) -> OperatorSpec {
        self.variadic_inputs = Some(ty);
        self
    }

    /// Outputs of any name, each of the type the graph file gives it.
    pub fn variadic_outputs(mut self) -> OperatorSpec {
        self.variadic_outputs = true;
        self
    }

    pub fn find_input(&self, name: &str) -> Option<&PortSpec> {
        self.inputs.iter().find(|p| p.name == name)
    }
    pub fn find_output(&self, name: &str) -> Option<&PortSpec> {
        self.outputs.iter().find(|p| p.name == name)
    }
    pub fn find_param(&self, name: &str) -> Option<&ParamSpec> {
        self.params.iter().find(|p| p.name == name)
    }
    /// Every parameter that has a default, set to it (what the engine starts from before it
    /// applies the graph file and `--set`).
    pub fn default_params(&self) -> crate::Params {
        let mut params = crate::Params::new();
        for p in &self.params {
            if let Some(default) = &p.default {
                params.set(p.name, default.clone());
            }
        }
        params
    }

    pub fn output_index(&self, name: &str) -> Option<usize> {
        self.outputs.iter().position(|p| p.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_param_type_serialises_to_json() {
        let spec = OperatorSpec::new("test/op", OperatorKind::Sink, "a sink")
            .param(ParamSpec::with_default("layout", ParamType::Choice(&["sequence", "latest"]), "sequence", "how"))
            .param(ParamSpec::with_default("n", ParamType::Int { min: Some(1), max: None }, 2i64, "count"))
            .param(ParamSpec::required("dir", ParamType::Path, "where"));
        let json = serde_json::to_value(&spec).expect("a spec serialises");
        assert_eq!(json["params"][0]["type"], serde_json::json!({"kind": "choice", "allowed": ["sequence", "latest"]}));
        assert_eq!(json["params"][1]["type"], serde_json::json!({"kind": "int", "allowed": {"min": 1, "max": null}}));
        assert_eq!(json["params"][2]["default"], serde_json::Value::Null);
        assert!(json["source"].as_str().unwrap().ends_with("runtime/api/src/spec.rs"), "{}", json["source"]);
    }

    #[test]
    fn list_types_check_length_elements_and_quaternions() {
        let joints = ParamType::FloatList { len: ListLen::exactly(6), min: Some(-6.3), max: Some(6.3) };
        assert!(joints.check_range(&ParamValue::from([0.0; 6])).is_ok());
        let err = joints.check_range(&ParamValue::from([0.0; 5])).unwrap_err();
        assert!(err.contains("5 numbers, expected 6 numbers"), "{err}");
        let err = joints.check_range(&ParamValue::from([0.0, 0.0, 7.0, 0.0, 0.0, 0.0])).unwrap_err();
        assert!(err.contains("element 2"), "{err}");
        assert!(joints.check_range(&ParamValue::from([0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0])).is_err());
        assert!(joints.check_range(&ParamValue::Float(1.0)).is_err());

        let pose = ParamType::Pose(PoseConvention::XyzQuaternion);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!(pose.check_range(&ParamValue::from([0.1, 0.2, 0.3, h, h, 0.0, 0.0])).is_ok());
        let err = pose.check_range(&ParamValue::from([0.1, 0.2, 0.3, 1.0, 1.0, 0.0, 0.0])).unwrap_err();
        assert!(err.contains("quaternion"), "{err}");

        let capsules = ParamType::FloatRows { columns: 7, rows: ListLen::any(), min: Some(-5.0), max: Some(5.0) };
        assert!(capsules.check_range(&ParamValue::from(vec![vec![0.0; 7], vec![0.1; 7]])).is_ok());
        let err = capsules.check_range(&ParamValue::from(vec![vec![0.0; 7], vec![0.1; 6]])).unwrap_err();
        assert!(err.contains("row 1 has 6"), "{err}");

        let names = ParamType::StringList { len: ListLen { min: 1, max: None } };
        assert!(names.check_range(&ParamValue::from(["floor"])).is_ok());
        assert!(names.check_range(&ParamValue::List(vec![])).is_err());
        assert!(names.check_range(&ParamValue::from(["floor", " "])).is_err());
    }
}
