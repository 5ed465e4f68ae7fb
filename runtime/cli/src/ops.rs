//! `cellflow ops [NAME] [--format text|json|markdown]`: the operators this build knows, from the same
//! registry the loader checks graphs against.

use std::io::{self, Write};
use std::process::ExitCode;

use cellflow_api::{OperatorSpec, ParamSpec, ParamType, PortSpec, PortType, PoseConvention, Registry};

#[derive(clap::Args)]
pub struct OpsArgs {
    /// Show one operator with its ports, message types and parameters.
    name: Option<String>,
    /// `text` for people, `json` for tools, `markdown` for the table in docs/architecture.md.
    #[arg(long, value_enum, default_value_t = OpsFormat::Text)]
    format: OpsFormat,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum OpsFormat {
    Text,
    Json,
    Markdown,
}

pub fn main(args: OpsArgs) -> anyhow::Result<ExitCode> {
    let registry = cellflow_cli::builtin_registry();
    let mut stdout = io::stdout().lock();
    write_ops(&args, &registry, &mut stdout)?;
    Ok(ExitCode::SUCCESS)
}

/// Writes the listing or one operator's details; an unknown name is an error with the nearest
/// names.
fn write_ops(args: &OpsArgs, registry: &Registry, out: &mut dyn Write) -> anyhow::Result<()> {
    match &args.name {
        None => match args.format {
            OpsFormat::Text => write_list(registry, out)?,
            OpsFormat::Markdown => write!(out, "{}", cellflow_cli::operator_table(registry))?,
            OpsFormat::Json => {
                let list: Vec<serde_json::Value> = registry
                    .iter()
                    .map(|e| {
                        serde_json::json!({
                            "name": e.spec.name,
                            "kind": kind_name(&e.spec),
                            "summary": e.spec.summary,
                            "source": e.spec.source,
                        })
                    })
                    .collect();
                writeln!(out, "{}", serde_json::to_string_pretty(&list)?)?;
            }
        },
        Some(name) => {
            let Some(entry) = registry.get(name) else {
                anyhow::bail!("unknown operator `{name}`; {}", cellflow_engine::loader::operator_hint(registry, name));
            };
            match args.format {
                OpsFormat::Text | OpsFormat::Markdown => write_spec(&entry.spec, out)?,
                OpsFormat::Json => writeln!(out, "{}", serde_json::to_string_pretty(&spec_json(&entry.spec))?)?,
            }
        }
    }
    Ok(())
}

/// One operator as JSON. Built by hand rather than with the spec's own `Serialize`, whose
/// internally tagged `ParamType` cannot represent `Choice` (serde refuses a tagged newtype
/// variant holding a sequence).
fn spec_json(spec: &OperatorSpec) -> serde_json::Value {
    let port = |p: &PortSpec| {
        let mut json = serde_json::json!({
            "name": p.name,
            "type": port_type_json(&p.ty),
            "required": p.required,
            "doc": p.doc,
            "default_queue": p.default_queue,
            "default_policy": p.default_policy.name(),
        });
        if let PortType::SameAs(input) = p.ty {
            json["same_as"] = input.into();
        }
        json
    };
    let param = |p: &ParamSpec| {
        let mut ty = serde_json::json!({ "kind": param_kind(&p.ty) });
        match &p.ty {
            ParamType::Int { min, max } => {
                ty["min"] = serde_json::json!(min);
                ty["max"] = serde_json::json!(max);
            }
            ParamType::Float { min, max } => {
                ty["min"] = serde_json::json!(min);
                ty["max"] = serde_json::json!(max);
            }
            ParamType::Choice(choices) => ty["choices"] = serde_json::json!(choices),
            ParamType::FloatList { len, min, max } => {
                ty["len"] = serde_json::json!(len);
                ty["min"] = serde_json::json!(min);
                ty["max"] = serde_json::json!(max);
            }
            ParamType::StringList { len } => ty["len"] = serde_json::json!(len),
            ParamType::FloatRows { columns, rows, min, max } => {
                ty["columns"] = serde_json::json!(columns);
                ty["rows"] = serde_json::json!(rows);
                ty["min"] = serde_json::json!(min);
                ty["max"] = serde_json::json!(max);
            }
            ParamType::StringRows { rows, columns } => {
                ty["rows"] = serde_json::json!(rows);
                ty["columns"] = serde_json::json!(columns);
            }
            ParamType::Pose(convention) => {
                ty["convention"] = serde_json::json!(convention);
                ty["len"] = serde_json::json!(convention.len());
            }
            ParamType::Bool | ParamType::String | ParamType::Path => {}
        }
        serde_json::json!({
            "name": p.name,
            "type": ty,
            "required": p.is_required(),
            "default": p.default,
            "doc": p.doc,
        })
    };
    serde_json::json!({
        "name": spec.name,
        "kind": kind_name(spec),
        "summary": spec.summary,
        "inputs": spec.inputs.iter().map(port).collect::<Vec<_>>(),
        "outputs": spec.outputs.iter().map(port).collect::<Vec<_>>(),
        "variadic_inputs": spec.variadic_inputs.as_ref().map(port_type_json),
        "params": spec.params.iter().map(param).collect::<Vec<_>>(),
        "source": spec.source,
    })
}

/// A message type name, `any`, or `same-as` (with the input named in `same_as`).
fn port_type_json(ty: &PortType) -> &'static str {
    match ty {
        PortType::Named(name) => name,
        PortType::Any => "any",
        PortType::SameAs(_) => "same-as",
    }
}

fn param_kind(ty: &ParamType) -> &'static str {
    match ty {
        ParamType::Bool => "bool",
        ParamType::Int { .. } => "int",
        ParamType::Float { .. } => "float",
        ParamType::String => "string",
        ParamType::Path => "path",
        ParamType::Choice(_) => "choice",
        ParamType::FloatList { .. } => "float-list",
        ParamType::StringList { .. } => "string-list",
        ParamType::FloatRows { .. } => "float-rows",
        ParamType::StringRows { .. } => "string-rows",
        ParamType::Pose(_) => "pose",
    }
}

fn kind_name(spec: &OperatorSpec) -> &'static str {
    match spec.kind {
        cellflow_api::OperatorKind::Source => "source",
        cellflow_api::OperatorKind::Transform => "transform",
        cellflow_api::OperatorKind::Sink => "sink",
    }
}

fn write_list(registry: &Registry, out: &mut dyn Write) -> io::Result<()> {
    let rows: Vec<Vec<String>> = registry
        .iter()
        .map(|e| vec![e.spec.name.to_string(), kind_name(&e.spec).to_string(), e.spec.summary.to_string()])
        .collect();
    write_table(&rows, "", out)?;
    writeln!(out, "\n{} operators; `cellflow ops NAME` shows one", registry.len())
}

fn write_spec(spec: &OperatorSpec, out: &mut dyn Write) -> io::Result<()> {
    writeln!(out, "{} ({})", spec.name, kind_name(spec))?;
    writeln!(out, "  {}", spec.summary)?;
    writeln!(out, "  source: {}", spec.source)?;
    writeln!(out, "\ninputs:")?;
    if spec.inputs.is_empty() && spec.variadic_inputs.is_none() {
        writeln!(out, "  (none)")?;
    }
    let inputs: Vec<Vec<String>> = spec.inputs.iter().map(input_row).collect();
    write_table(&inputs, "  ", out)?;
    if let Some(ty) = &spec.variadic_inputs {
        writeln!(out, "  any name: {} each (queue 4, block unless the graph says)", ty.describe())?;
    }
    writeln!(out, "\noutputs:")?;
    if spec.outputs.is_empty() {
        writeln!(out, "  (none)")?;
    }
    let outputs: Vec<Vec<String>> =
        spec.outputs.iter().map(|p| vec![p.name.to_string(), p.ty.describe(), p.doc.to_string()]).collect();
    write_table(&outputs, "  ", out)?;
    writeln!(out, "\nparams:")?;
    if spec.params.is_empty() {
        writeln!(out, "  (none)")?;
    }
    let params: Vec<Vec<String>> = spec.params.iter().map(param_row).collect();
    write_table(&params, "  ", out)
}

fn input_row(port: &PortSpec) -> Vec<String> {
    vec![
        port.name.to_string(),
        port.ty.describe(),
        if port.required { "required" } else { "optional" }.to_string(),
        format!("queue {}, {}", port.default_queue, port.default_policy.name()),
        port.doc.to_string(),
    ]
}

fn param_row(param: &ParamSpec) -> Vec<String> {
    let default = match &param.default {
        None => "required".to_string(),
        Some(value) => format!("default {value}"),
    };
    vec![param.name.to_string(), param_type_text(&param.ty), default, param.doc.to_string()]
}

/// `integer >= 0`, `number in 0..=1`, `one of tum|icl`, `path`.
fn param_type_text(ty: &ParamType) -> String {
    fn range(min: Option<String>, max: Option<String>) -> String {
        match (min, max) {
            (Some(a), Some(b)) => format!(" in {a}..={b}"),
            (Some(a), None) => format!(" >= {a}"),
            (None, Some(b)) => format!(" <= {b}"),
            (None, None) => String::new(),
        }
    }
    match ty {
        ParamType::Bool => "bool".into(),
        ParamType::Int { min, max } => {
            format!("integer{}", range(min.map(|v| v.to_string()), max.map(|v| v.to_string())))
        }
        ParamType::Float { min, max } => {
            format!("number{}", range(min.map(|v| v.to_string()), max.map(|v| v.to_string())))
        }
        ParamType::String => "string".into(),
        ParamType::Path => "path".into(),
        ParamType::Choice(choices) => format!("one of {}", choices.join("|")),
        ParamType::FloatList { len, min, max } => {
            let each = range(min.map(|v| v.to_string()), max.map(|v| v.to_string()));
            if each.is_empty() {
                format!("list of {}", len.describe("numbers"))
            } else {
                format!("list of {}, each{each}", len.describe("numbers"))
            }
        }
        ParamType::StringList { len } => format!("list of {}", len.describe("strings")),
        ParamType::FloatRows { columns, rows, min, max } => {
            let each = range(min.map(|v| v.to_string()), max.map(|v| v.to_string()));
            format!(
                "list of {} of {columns} numbers{}",
                rows.describe("rows"),
                if each.is_empty() { String::new() } else { format!(", each{each}") }
            )
        }
        ParamType::StringRows { rows, columns } => {
            format!("list of {} of {}", rows.describe("rows"), columns.describe("strings"))
        }
        ParamType::Pose(PoseConvention::XyzQuaternion) => "pose [x, y, z, qx, qy, qz, qw]".into(),
        ParamType::Pose(PoseConvention::XyzRotationVector) => "pose [x, y, z, rx, ry, rz]".into(),
    }
}

/// Cells longer than this do not widen their column: they push the rest of their own row
/// right instead, so one long default or type does not spread every other row apart.
const MAX_ALIGNED_WIDTH: usize = 36;

/// Left-aligned columns, two spaces apart; the last column is not padded.
fn write_table(rows: &[Vec<String>], indent: &str, out: &mut dyn Write) -> io::Result<()> {
    let columns = rows.iter().map(Vec::len).max().unwrap_or(0);
    let widths: Vec<usize> = (0..columns)
        .map(|c| {
            let fitting = rows.iter().filter_map(|r| r.get(c)).map(|s| s.chars().count());
            fitting.filter(|&w| w <= MAX_ALIGNED_WIDTH).max().unwrap_or(0)
        })
        .collect();
    for row in rows {
        let mut line = indent.to_string();
        for (c, cell) in row.iter().enumerate() {
            if c + 1 == row.len() {
                line.push_str(cell);
            } else {
                line.push_str(&format!("{cell:<width$}  ", width = widths[c]));
            }
        }
        writeln!(out, "{}", line.trim_end())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use cellflow_api::ListLen;

    fn run(name: Option<&str>, format: OpsFormat) -> anyhow::Result<String> {
        let args = OpsArgs { name: name.map(str::to_string), format };
        let mut out = Vec::new();
        write_ops(&args, &cellflow_cli::builtin_registry(), &mut out)?;
        Ok(String::from_utf8(out)?)
    }

    #[test]
    fn lists_every_registered_operator() {
        let text = run(None, OpsFormat::Text).expect("lists");
        let registry = cellflow_cli::builtin_registry();
        assert!(!registry.is_empty());
        for entry in registry.iter() {
            let line = text.lines().find(|l| l.starts_with(entry.spec.name)).expect("a line per operator");
            assert!(line.contains(entry.spec.summary), "{line}");
        }
    }

    #[test]
    fn json_list_has_name_kind_summary_source() {
        let json: serde_json::Value = serde_json::from_str(&run(None, OpsFormat::Json).expect("lists")).expect("json");
        let list = json.as_array().expect("an array");
        assert_eq!(list.len(), cellflow_cli::builtin_registry().len());
        assert!(list.iter().all(|op| op["name"].is_string() && op["kind"].is_string() && op["summary"].is_string()));
        assert!(list.iter().all(|op| op["source"].as_str().is_some_and(|s| s.ends_with(".rs"))), "{json}");
    }

    #[test]
    fn shows_one_operator_with_ports_and_params() {
        let registry = cellflow_cli::builtin_registry();
        for entry in registry.iter() {
            let text = run(Some(entry.spec.name), OpsFormat::Text).expect("shows");
            assert!(text.starts_with(&format!("{} (", entry.spec.name)), "{text}");
            for port in entry.spec.inputs.iter().chain(&entry.spec.outputs) {
                assert!(text.contains(port.name) && text.contains(&port.ty.describe()), "{text}");
            }
            for param in &entry.spec.params {
                // The first word, not a prefix: `mode` must not find the line of `model`; and
                // under `params:`, since a port may share a parameter's name (`vision/lseg`'s
                // `labels`).
                let line = text
                    .lines()
                    .skip_while(|l| *l != "params:")
                    .find(|l| l.split_whitespace().next() == Some(param.name))
                    .expect("a line per param");
                match &param.default {
                    Some(default) => assert!(line.contains(&format!("default {default}")), "{line}"),
                    None => assert!(line.contains("required"), "{line}"),
                }
            }
            let json: serde_json::Value =
                serde_json::from_str(&run(Some(entry.spec.name), OpsFormat::Json).expect("shows")).expect("json");
            assert_eq!(json["name"], entry.spec.name);
            assert_eq!(json["params"].as_array().map(Vec::len), Some(entry.spec.params.len()));
            for (param, json) in entry.spec.params.iter().zip(json["params"].as_array().into_iter().flatten()) {
                assert_eq!(json["name"], param.name);
                assert_eq!(json["required"], param.is_required());
                if let ParamType::Choice(choices) = param.ty {
                    assert_eq!(json["type"]["choices"], serde_json::json!(choices));
                }
            }
        }
    }

    #[test]
    fn unknown_name_suggests_the_nearest() {
        let err = run(Some("debug/prnt"), OpsFormat::Text).expect_err("unknown");
        assert_eq!(err.to_string(), "unknown operator `debug/prnt`; did you mean `debug/print`?");
    }

    #[test]
    fn param_types_read_naturally() {
        assert_eq!(param_type_text(&ParamType::Int { min: Some(0), max: None }), "integer >= 0");
        assert_eq!(param_type_text(&ParamType::Float { min: Some(0.0), max: Some(1.5) }), "number in 0..=1.5");
        assert_eq!(param_type_text(&ParamType::Choice(&["a", "b"])), "one of a|b");
        let joints = ParamType::FloatList { len: ListLen::exactly(6), min: Some(-3.5), max: Some(3.5) };
        assert_eq!(param_type_text(&joints), "list of 6 numbers, each in -3.5..=3.5");
        assert_eq!(param_type_text(&ParamType::StringList { len: ListLen::any() }), "list of strings");
        let rows = ParamType::FloatRows { columns: 7, rows: ListLen::any(), min: None, max: None };
        assert_eq!(param_type_text(&rows), "list of rows of 7 numbers");
        assert_eq!(param_type_text(&ParamType::Pose(PoseConvention::XyzQuaternion)), "pose [x, y, z, qx, qy, qz, qw]");
    }

    #[test]
    fn a_long_cell_does_not_widen_its_column() {
        let rows = vec![
            vec!["a".to_string(), "short".to_string(), "doc a".to_string()],
            vec!["b".to_string(), "x".repeat(50), "doc b".to_string()],
        ];
        let mut out = Vec::new();
        write_table(&rows, "", &mut out).expect("writes");
        let text = String::from_utf8(out).expect("utf-8");
        assert_eq!(text.lines().next(), Some("a  short  doc a"));
        assert_eq!(text.lines().nth(1), Some(format!("b  {}  doc b", "x".repeat(50)).as_str()));
    }
}
