//! Typing a YAML value as a parameter of the type an operator declared.
//!
//! The rules are strict so that a graph means what it looks like: a `Bool` needs a YAML
//! boolean, an `Int` a YAML integer, a `Float` an integer or a number, and `String`, `Path`
//! and `Choice` a string (so `label: 15` is an error with a hint to quote it, not a silent
//! conversion). The list types (`FloatList`, `StringList`, `FloatRows`, `Pose`) need a YAML
//! sequence (`start_joints: [0, -1.57, 1.57, -1.57, -1.57, 0]`): a comma string is refused with
//! the sequence it should have been. Length, every element's range and a pose's quaternion are
//! checked here, and a problem inside a list points at the element it is in. Values written in
//! the file and values given with `--set` go through the same function.

use cellflow_api::{ListLen, ParamSpec, ParamType, ParamValue, PoseConvention, QUATERNION_NORM_TOLERANCE};

use super::yaml_tree::{Position, YamlNode, YamlValue};

/// Whether a problem is about the kind of value or about its range (length, choices).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum ProblemKind {
    WrongType,
    OutOfRange,
}

/// Why a value is not acceptable for a parameter.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct ParamProblem {
    pub kind: ProblemKind,
    /// What follows "parameter `P` of node `N` ": `should be a number, found a string`,
    /// `is out of range: -2 is outside the range >= 0`, `has 5 numbers, expected 6 numbers`.
    pub what: String,
    pub hint: String,
    /// The element of a list the problem is in (or the span of a pose's quaternion); `None`
    /// when it is about the whole value.
    pub at: Option<Position>,
}

impl ParamProblem {
    fn wrong_type(what: String, hint: String, at: Option<Position>) -> ParamProblem {
        ParamProblem { kind: ProblemKind::WrongType, what, hint, at }
    }
    fn out_of_range(what: String, hint: String, at: Option<Position>) -> ParamProblem {
        ParamProblem { kind: ProblemKind::OutOfRange, what, hint, at }
    }
}

/// Types `value` as parameter `spec`, checking range, choices, lengths and quaternions.
pub(super) fn typed(spec: &ParamSpec, value: &YamlNode) -> Result<ParamValue, ParamProblem> {
    match &spec.ty {
        ParamType::FloatList { len, min, max } => float_list(spec, value, *len, *min, *max),
        ParamType::StringList { len } => string_list(spec, value, *len),
        ParamType::FloatRows { columns, rows, min, max } => float_rows(spec, value, *columns, *rows, *min, *max),
        ParamType::StringRows { rows, columns } => string_rows(spec, value, *rows, *columns),
        ParamType::Pose(convention) => pose(spec, value, *convention),
        ParamType::Bool
        | ParamType::Int { .. }
        | ParamType::Float { .. }
        | ParamType::String
        | ParamType::Path
        | ParamType::Choice(_) => scalar(spec, &value.value),
    }
}

fn scalar(spec: &ParamSpec, value: &YamlValue) -> Result<ParamValue, ParamProblem> {
    let typed = match (&spec.ty, value) {
        (ParamType::Bool, YamlValue::Bool(v)) => ParamValue::Bool(*v),
        (ParamType::Int { .. }, YamlValue::Int(v)) => ParamValue::Int(*v),
        (ParamType::Float { .. }, YamlValue::Int(v)) => ParamValue::Float(*v as f64),
        (ParamType::Float { .. }, YamlValue::Float(v)) => ParamValue::Float(*v),
        (ParamType::String | ParamType::Path | ParamType::Choice(_), YamlValue::String(v)) => {
            ParamValue::String(v.clone())
        }
        (ty, found) => {
            let what = format!("should be {}, found {}", ty.name(), found.kind_name());
            return Err(ParamProblem::wrong_type(what, wrong_type_hint(spec, found), None));
        }
    };
    spec.ty
        .check_range(&typed)
        .map_err(|reason| ParamProblem::out_of_range(format!("is out of range: {reason}"), describe(spec), None))?;
    Ok(typed)
}

fn wrong_type_hint(spec: &ParamSpec, found: &YamlValue) -> String {
    let fix = match (&spec.ty, found) {
        (ParamType::String | ParamType::Path | ParamType::Choice(_), YamlValue::Int(_) | YamlValue::Float(_))
        | (ParamType::String | ParamType::Path | ParamType::Choice(_), YamlValue::Bool(_)) => {
            Some("quote the value to make it a string".to_string())
        }
        // Integers beyond i64 reach the tree as floats.
        (ParamType::Int { .. }, YamlValue::Float(v)) if v.fract() == 0.0 && v.abs() >= 9.2e18 => {
            Some(format!("the number is too large for an integer (at most {})", i64::MAX))
        }
        (ParamType::Int { .. }, YamlValue::Float(_)) => Some("write a whole number".to_string()),
        (ParamType::Int { .. } | ParamType::Float { .. }, YamlValue::String(s)) if s.trim().parse::<f64>().is_ok() => {
            Some("remove the quotes to make it a number".to_string())
        }
        (ParamType::Bool, YamlValue::String(s)) if ["true", "false"].contains(&s.trim()) => {
            Some("remove the quotes to make it a boolean".to_string())
        }
        (ParamType::Bool, YamlValue::String(_)) => Some("write `true` or `false`".to_string()),
        (
            ParamType::FloatList { .. }
            | ParamType::StringList { .. }
            | ParamType::FloatRows { .. }
            | ParamType::StringRows { .. }
            | ParamType::Pose(_),
            YamlValue::String(text),
        ) => Some(sequence_instead_of_string(spec, text)),
        (
            ParamType::FloatList { .. }
            | ParamType::StringList { .. }
            | ParamType::FloatRows { .. }
            | ParamType::StringRows { .. }
            | ParamType::Pose(_),
            _,
        ) => Some("write a YAML sequence `[a, b, c]`".to_string()),
        _ => None,
    };
    match fix {
        Some(fix) => format!("{fix}; {}", describe(spec)),
        None => describe(spec),
    }
}

/// The fix for a list written the old way, as a comma string (`"0, -1.57, 1.57"`, rows split by
/// `;`): the YAML sequence it should be, when that is short enough to show.
fn sequence_instead_of_string(spec: &ParamSpec, text: &str) -> String {
    const GENERIC: &str = "write a YAML sequence `[a, b, c]`, not a comma string";
    let numbers = |part: &str| -> Option<String> {
        let items: Vec<&str> = part.split(',').map(str::trim).collect();
        items.iter().all(|i| i.parse::<f64>().is_ok()).then(|| format!("[{}]", items.join(", ")))
    };
    let suggestion = match &spec.ty {
        ParamType::FloatList { .. } | ParamType::Pose(_) => numbers(text),
        ParamType::FloatRows { .. } => {
            text.split(';').map(numbers).collect::<Option<Vec<String>>>().map(|rows| format!("[{}]", rows.join(", ")))
        }
        ParamType::StringList { .. } => {
            let items: Vec<&str> = text.split(',').map(str::trim).filter(|s| !s.is_empty()).collect();
            let plain = items.iter().all(|s| s.chars().all(|c| c.is_alphanumeric() || "_-./ ".contains(c)));
            plain.then(|| format!("[{}]", items.join(", ")))
        }
        _ => None,
    };
    match suggestion {
        Some(sequence) if sequence.chars().count() <= 100 => format!("{GENERIC}: `{}: {sequence}`", spec.name),
        _ => GENERIC.to_string(),
    }
}

/// The elements of a YAML sequence, or the problem that `value` is not one.
fn sequence<'v>(spec: &ParamSpec, value: &'v YamlNode) -> Result<&'v [YamlNode], ParamProblem> {
    match &value.value {
        YamlValue::Seq(items) => Ok(items),
        other => {
            let what = format!("should be {}, found {}", spec.ty.name(), other.kind_name());
            Err(ParamProblem::wrong_type(what, wrong_type_hint(spec, other), None))
        }
    }
}

fn check_len(spec: &ParamSpec, len: ListLen, n: usize, noun: &str) -> Result<(), ParamProblem> {
    if len.contains(n) {
        return Ok(());
    }
    let what = format!("has {n} {}, expected {}", plural(n, noun), len.describe(&format!("{noun}s")));
    Err(ParamProblem::out_of_range(what, describe(spec), None))
}

fn plural(n: usize, noun: &str) -> String {
    if n == 1 { noun.to_string() } else { format!("{noun}s") }
}

/// One number of a list, finite and within `min..=max`; `label` says which (`element 3 of 6`).
fn number(
    spec: &ParamSpec,
    element: &YamlNode,
    label: &str,
    min: Option<f64>,
    max: Option<f64>,
) -> Result<f64, ParamProblem> {
    let x = match element.value {
        YamlValue::Int(v) => v as f64,
        YamlValue::Float(v) => v,
        ref other => {
            let what = format!("should be {}, but {label} is {}", spec.ty.name(), other.kind_name());
            let hint = match other {
                YamlValue::String(s) if s.trim().parse::<f64>().is_ok() => {
                    format!("remove the quotes to make it a number; {}", describe(spec))
                }
                _ => describe(spec),
            };
            return Err(ParamProblem::wrong_type(what, hint, Some(element.pos)));
        }
    };
    if !x.is_finite() {
        let what = format!("is out of range: {label} is {}, not a finite number", ParamValue::Float(x));
        return Err(ParamProblem::out_of_range(what, describe(spec), Some(element.pos)));
    }
    if min.is_some_and(|m| x < m) || max.is_some_and(|m| x > m) {
        let what = format!("is out of range: {label} is {}, outside {}", ParamValue::Float(x), range_text(min, max));
        return Err(ParamProblem::out_of_range(what, describe(spec), Some(element.pos)));
    }
    Ok(x)
}

fn float_list(
    spec: &ParamSpec,
    value: &YamlNode,
    len: ListLen,
    min: Option<f64>,
    max: Option<f64>,
) -> Result<ParamValue, ParamProblem> {
    let items = sequence(spec, value)?;
    check_len(spec, len, items.len(), "number")?;
    numbers(spec, items, "element", min, max)
}

fn numbers(
    spec: &ParamSpec,
    items: &[YamlNode],
    prefix: &str,
    min: Option<f64>,
    max: Option<f64>,
) -> Result<ParamValue, ParamProblem> {
    let n = items.len();
    let values = items
        .iter()
        .enumerate()
        .map(|(i, item)| number(spec, item, &format!("{prefix} {} of {n}", i + 1), min, max).map(ParamValue::Float))
        .collect::<Result<Vec<ParamValue>, ParamProblem>>()?;
    Ok(ParamValue::List(values))
}

fn string_list(spec: &ParamSpec, value: &YamlNode, len: ListLen) -> Result<ParamValue, ParamProblem> {
    let items = sequence(spec, value)?;
    check_len(spec, len, items.len(), "string")?;
    let n = items.len();
    let mut values = Vec::with_capacity(n);
    for (i, item) in items.iter().enumerate() {
        let label = format!("element {} of {n}", i + 1);
        match &item.value {
            YamlValue::String(s) if !s.trim().is_empty() => values.push(ParamValue::String(s.clone())),
            YamlValue::String(_) => {
                let what = format!("is out of range: {label} is empty");
                return Err(ParamProblem::out_of_range(what, describe(spec), Some(item.pos)));
            }
            other => {
                let what = format!("should be {}, but {label} is {}", spec.ty.name(), other.kind_name());
                let hint = match other {
                    YamlValue::Int(_) | YamlValue::Float(_) | YamlValue::Bool(_) => {
                        format!("quote the element to make it a string; {}", describe(spec))
                    }
                    _ => describe(spec),
                };
                return Err(ParamProblem::wrong_type(what, hint, Some(item.pos)));
            }
        }
    }
    Ok(ParamValue::List(values))
}

/// Rows of strings (`[[table, desk], [cabinet, cupboard]]`): each row is checked as a string
/// list of `columns` strings, at the row's position.
fn string_rows(
    spec: &ParamSpec,
    value: &YamlNode,
    rows: ListLen,
    columns: ListLen,
) -> Result<ParamValue, ParamProblem> {
    let items = sequence(spec, value)?;
    check_len(spec, rows, items.len(), "row")?;
    let n = items.len();
    let mut values = Vec::with_capacity(n);
    for (r, row) in items.iter().enumerate() {
        if !matches!(row.value, YamlValue::Seq(_)) {
            let what = format!("should be {}, but row {} of {n} is {}", spec.ty.name(), r + 1, row.value.kind_name());
            let hint = format!("write each row as a sequence, `[[a, b], [c, d]]`; {}", describe(spec));
            return Err(ParamProblem::wrong_type(what, hint, Some(row.pos)));
        }
        values.push(string_list(spec, row, columns)?);
    }
    Ok(ParamValue::List(values))
}

fn float_rows(
    spec: &ParamSpec,
    value: &YamlNode,
    columns: usize,
    rows: ListLen,
    min: Option<f64>,
    max: Option<f64>,
) -> Result<ParamValue, ParamProblem> {
    let items = sequence(spec, value)?;
    check_len(spec, rows, items.len(), "row")?;
    let n = items.len();
    let mut values = Vec::with_capacity(n);
    for (r, row) in items.iter().enumerate() {
        let label = format!("row {} of {n}", r + 1);
        let YamlValue::Seq(cells) = &row.value else {
            let what = format!("should be {}, but {label} is {}", spec.ty.name(), row.value.kind_name());
            let hint = format!("write each row as a sequence, `[[a, b, c], [d, e, f]]`; {}", describe(spec));
            return Err(ParamProblem::wrong_type(what, hint, Some(row.pos)));
        };
        if cells.len() != columns {
            let what = format!("has {} {} in {label}, expected {columns}", cells.len(), plural(cells.len(), "number"));
            return Err(ParamProblem::out_of_range(what, describe(spec), Some(row.pos)));
        }
        values.push(numbers(spec, cells, &format!("{label}, element"), min, max)?);
    }
    Ok(ParamValue::List(values))
}

fn pose(spec: &ParamSpec, value: &YamlNode, convention: PoseConvention) -> Result<ParamValue, ParamProblem> {
    let items = sequence(spec, value)?;
    if items.len() != convention.len() {
        let what =
            format!("has {} {}, a pose here is {}", items.len(), plural(items.len(), "number"), convention.describe());
        return Err(ParamProblem::out_of_range(what, describe(spec), None));
    }
    let typed = numbers(spec, items, "element", None, None)?;
    if convention == PoseConvention::XyzQuaternion {
        let q: Vec<f64> = items[3..].iter().filter_map(|i| as_number(&i.value)).collect();
        let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            let what = format!("has a quaternion of length {}, not 1", short(norm));
            let fix = if norm > 0.0 {
                let unit: Vec<String> = q.iter().map(|x| short(x / norm)).collect();
                format!("divided by its length, the quaternion is [{}]", unit.join(", "))
            } else {
                "a rotation needs a non-zero quaternion; no rotation is [0, 0, 0, 1]".to_string()
            };
            let hint = format!("{fix}; {}", describe(spec));
            return Err(ParamProblem::out_of_range(what, hint, span(&items[3..])));
        }
    }
    Ok(typed)
}

fn as_number(value: &YamlValue) -> Option<f64> {
    match value {
        YamlValue::Int(v) => Some(*v as f64),
        YamlValue::Float(v) => Some(*v),
        _ => None,
    }
}

/// From the first element to the end of the last, when they are on one line.
fn span(items: &[YamlNode]) -> Option<Position> {
    let (first, last) = (items.first()?, items.last()?);
    if first.pos.line != last.pos.line {
        return Some(first.pos);
    }
    let end = last.pos.column.saturating_add(last.pos.len);
    Some(Position { len: end.saturating_sub(first.pos.column), ..first.pos })
}

/// At most six decimals, trailing zeros dropped: `1.414214`, `0.5`, `0`.
fn short(x: f64) -> String {
    let text = format!("{x:.6}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    if text == "-0" { "0".to_string() } else { text.to_string() }
}

/// `` `fps` is a number >= 0: frames per second `` — what the parameter wants.
pub(super) fn describe(spec: &ParamSpec) -> String {
    let ty = match &spec.ty {
        ParamType::Int { min, max } => {
            format!("an integer{}", range_suffix(min.map(|v| v as f64), max.map(|v| v as f64)))
        }
        ParamType::Float { min, max } => format!("a number{}", range_suffix(*min, *max)),
        ParamType::Choice(choices) => {
            format!("one of {}", choices.iter().map(|c| format!("`{c}`")).collect::<Vec<_>>().join(", "))
        }
        ParamType::FloatList { len, min, max } => {
            let each = range_suffix(*min, *max);
            let each = if each.is_empty() { String::new() } else { format!(", each{each}") };
            format!("a list of {}{each}", len.describe("numbers"))
        }
        ParamType::StringList { len } => format!("a list of {}", len.describe("strings")),
        ParamType::FloatRows { columns, rows, min, max } => {
            format!("a list of {}, each a list of {columns} numbers{}", rows.describe("rows"), range_suffix(*min, *max))
        }
        ParamType::StringRows { rows, columns } => {
            format!("a list of {}, each a list of {}", rows.describe("rows"), columns.describe("strings"))
        }
        ParamType::Pose(convention) => format!("a pose {}", convention.describe()),
        ParamType::Bool | ParamType::String | ParamType::Path => spec.ty.name().to_string(),
    };
    if spec.doc.is_empty() {
        format!("`{}` is {ty}", spec.name)
    } else {
        format!("`{}` is {ty}: {}", spec.name, spec.doc)
    }
}

fn range_suffix(min: Option<f64>, max: Option<f64>) -> String {
    match (min, max) {
        (Some(a), Some(b)) => format!(" in {a}..={b}"),
        (Some(a), None) => format!(" >= {a}"),
        (None, Some(b)) => format!(" <= {b}"),
        (None, None) => String::new(),
    }
}

fn range_text(min: Option<f64>, max: Option<f64>) -> String {
    match (min, max) {
        (Some(a), Some(b)) => format!("the range {a}..={b}"),
        (Some(a), None) => format!("the range >= {a}"),
        (None, Some(b)) => format!("the range <= {b}"),
        (None, None) => "the finite numbers".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loader::yaml_tree;

    fn spec(ty: ParamType) -> ParamSpec {
        ParamSpec::required("p", ty, "a doc")
    }

    fn node(value: YamlValue) -> YamlNode {
        YamlNode { value, pos: Position { line: 1, column: 1, len: 1 } }
    }

    /// `text` read as YAML, the way a value in a file or after `--set` is.
    fn yaml(text: &str) -> YamlNode {
        yaml_tree::parse(text).expect("valid YAML")
    }

    #[test]
    fn accepts_matching_kinds() {
        assert_eq!(typed(&spec(ParamType::Bool), &node(YamlValue::Bool(true))), Ok(ParamValue::Bool(true)));
        let int = spec(ParamType::Int { min: Some(1), max: None });
        assert_eq!(typed(&int, &node(YamlValue::Int(3))), Ok(ParamValue::Int(3)));
        let float = spec(ParamType::Float { min: None, max: None });
        assert_eq!(typed(&float, &node(YamlValue::Int(3))), Ok(ParamValue::Float(3.0)));
        let choice = spec(ParamType::Choice(&["tum", "icl"]));
        assert_eq!(typed(&choice, &node(YamlValue::String("icl".into()))), Ok(ParamValue::String("icl".into())));
    }

    #[test]
    fn rejects_other_kinds_with_a_fix() {
        let err = typed(&spec(ParamType::String), &node(YamlValue::Int(15))).unwrap_err();
        assert_eq!(err.kind, ProblemKind::WrongType);
        assert_eq!(err.what, "should be a string, found an integer");
        assert!(err.hint.starts_with("quote the value"), "{}", err.hint);
        let err = typed(&spec(ParamType::Int { min: None, max: None }), &node(YamlValue::Float(1.5))).unwrap_err();
        assert!(err.hint.starts_with("write a whole number"), "{}", err.hint);
        let err = typed(&spec(ParamType::Int { min: None, max: None }), &yaml("99999999999999999999")).unwrap_err();
        assert!(err.hint.starts_with("the number is too large for an integer"), "{}", err.hint);
    }

    #[test]
    fn checks_range_and_choices() {
        let int = spec(ParamType::Int { min: Some(1), max: Some(10) });
        let err = typed(&int, &node(YamlValue::Int(0))).unwrap_err();
        assert_eq!(err.kind, ProblemKind::OutOfRange);
        assert!(err.what.contains("1..=10"), "{}", err.what);
        let choice = spec(ParamType::Choice(&["tum"]));
        let err = typed(&choice, &node(YamlValue::String("x".into()))).unwrap_err();
        assert_eq!(err.kind, ProblemKind::OutOfRange);
    }

    #[test]
    fn float_lists_become_lists_of_numbers_checked_element_by_element() {
        let joints = spec(ParamType::FloatList { len: ListLen::exactly(3), min: Some(-1.0), max: Some(1.0) });
        assert_eq!(typed(&joints, &yaml("[0, -0.5, 1]")), Ok(ParamValue::from([0.0, -0.5, 1.0])));
        assert_eq!(typed(&joints, &yaml("- 0\n- 0.5\n- 1\n")), Ok(ParamValue::from([0.0, 0.5, 1.0])));

        let err = typed(&joints, &yaml("[0, 0.5]")).unwrap_err();
        assert_eq!(
            (err.kind, err.what.as_str(), err.at),
            (ProblemKind::OutOfRange, "has 2 numbers, expected 3 numbers", None)
        );

        let err = typed(&joints, &yaml("[0, 2.5, 1]")).unwrap_err();
        assert_eq!(err.what, "is out of range: element 2 of 3 is 2.5, outside the range -1..=1");
        assert_eq!(err.at.map(|p| (p.line, p.column, p.len)), Some((1, 5, 3)));

        // The YAML reader refuses `.nan` and `.inf` itself; a tree built otherwise is checked too.
        assert!(yaml_tree::parse("[0, .nan, 1]").is_err() && yaml_tree::parse("[.inf]").is_err());
        let nan =
            YamlValue::Seq(vec![node(YamlValue::Int(0)), node(YamlValue::Float(f64::NAN)), node(YamlValue::Int(1))]);
        let err = typed(&joints, &node(nan)).unwrap_err();
        assert_eq!(err.what, "is out of range: element 2 of 3 is NaN, not a finite number");

        let err = typed(&joints, &yaml("[0, \"0.5\", 1]")).unwrap_err();
        assert_eq!(err.kind, ProblemKind::WrongType);
        assert_eq!(err.what, "should be a list of numbers, but element 2 of 3 is a string");
        assert!(err.hint.starts_with("remove the quotes"), "{}", err.hint);
    }

    #[test]
    fn a_comma_string_is_refused_with_the_sequence_it_should_be() {
        let joints = spec(ParamType::FloatList { len: ListLen::exactly(3), min: None, max: None });
        let err = typed(&joints, &yaml("\"0, -1.57, 1.57\"")).unwrap_err();
        assert_eq!(err.what, "should be a list of numbers, found a string");
        assert!(
            err.hint.starts_with("write a YAML sequence `[a, b, c]`, not a comma string: `p: [0, -1.57, 1.57]`"),
            "{}",
            err.hint
        );

        let classes = spec(ParamType::StringList { len: ListLen::any() });
        let err = typed(&classes, &yaml("floor,wall")).unwrap_err();
        assert!(err.hint.contains("`p: [floor, wall]`"), "{}", err.hint);

        let rows = spec(ParamType::FloatRows { columns: 2, rows: ListLen::any(), min: None, max: None });
        let err = typed(&rows, &yaml("\"1, 2; 3, 4\"")).unwrap_err();
        assert!(err.hint.contains("`p: [[1, 2], [3, 4]]`"), "{}", err.hint);
    }

    #[test]
    fn string_lists_and_rows() {
        let classes = spec(ParamType::StringList { len: ListLen { min: 1, max: None } });
        assert_eq!(typed(&classes, &yaml("[floor, wall]")), Ok(ParamValue::from(["floor", "wall"])));
        let err = typed(&classes, &yaml("[]")).unwrap_err();
        assert_eq!(err.what, "has 0 strings, expected at least 1 string");
        let err = typed(&classes, &yaml("[floor, 3]")).unwrap_err();
        assert!(err.hint.starts_with("quote the element"), "{}", err.hint);
        let err = typed(&classes, &yaml("[floor, '']")).unwrap_err();
        assert_eq!(err.what, "is out of range: element 2 of 2 is empty");

        let rows = spec(ParamType::FloatRows { columns: 2, rows: ListLen::any(), min: Some(0.0), max: None });
        assert_eq!(typed(&rows, &yaml("[[1, 2], [3, 4]]")), Ok(ParamValue::from(vec![vec![1.0, 2.0], vec![3.0, 4.0]])));
        let err = typed(&rows, &yaml("[[1, 2], [3]]")).unwrap_err();
        assert_eq!(err.what, "has 1 number in row 2 of 2, expected 2");
        let err = typed(&rows, &yaml("[[1, 2], [3, -4]]")).unwrap_err();
        assert_eq!(err.what, "is out of range: row 2 of 2, element 2 of 2 is -4, outside the range >= 0");
        assert_eq!(err.at.map(|p| p.column), Some(14));
        let err = typed(&rows, &yaml("[[1, 2], 3]")).unwrap_err();
        assert_eq!(err.what, "should be a list of rows of numbers, but row 2 of 2 is an integer");
    }

    #[test]
    fn poses_need_their_length_and_a_unit_quaternion() {
        let tcp = spec(ParamType::Pose(PoseConvention::XyzQuaternion));
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let good = format!("[0.1, 0.2, 0.3, {h}, {h}, 0, 0]");
        assert!(typed(&tcp, &yaml(&good)).is_ok());
        let err = typed(&tcp, &yaml("[0.1, 0.2, 0.3, 1, 1, 0, 0]")).unwrap_err();
        assert_eq!(err.what, "has a quaternion of length 1.414214, not 1");
        assert!(
            err.hint.starts_with("divided by its length, the quaternion is [0.707107, 0.707107, 0, 0]"),
            "{}",
            err.hint
        );
        // The span runs from qx to the end of qw.
        assert_eq!(err.at.map(|p| (p.column, p.len)), Some((17, 10)));
        let err = typed(&tcp, &yaml("[0, 0, 0, 0, 0, 0, 0]")).unwrap_err();
        assert!(err.hint.contains("non-zero quaternion"), "{}", err.hint);
        let err = typed(&tcp, &yaml("[0, 0, 0, 0, 0, 1]")).unwrap_err();
        assert_eq!(err.what, "has 6 numbers, a pose here is [x, y, z, qx, qy, qz, qw] (m, unit quaternion)");

        let rotvec = spec(ParamType::Pose(PoseConvention::XyzRotationVector));
        assert!(typed(&rotvec, &yaml("[0, 0, 0.5, 0, 3.14, 0]")).is_ok());
    }
}
