//! `process:` and `restart:` of a node: which OS process runs it and what the
//! supervisor does when that process dies. Checked here: the process name's spelling, the
//! restart policy's name and fields, that `restart:` comes with a `process:`, and that the
//! nodes of one process agree on its policy.

use std::time::Duration;

use super::DiagnosticSink;
use super::document::NodeDoc;
use super::nearest;
use super::yaml_tree::{Located, YamlNode, YamlValue};
use crate::diagnostic::DiagnosticKind;
use crate::model::RestartPolicy;
use crate::model::bounds::{MAX_BACKOFF, MAX_RESTART_WINDOW, MAX_RESTARTS, MIN_RESTART_WINDOW};

const RESTART_FIELDS: &[&str] = &["policy", "max_restarts", "window_s", "backoff_ms", "max_backoff_ms"];

/// `process: NAME`, with NAME in `[a-z0-9][a-z0-9_-]*` (it becomes part of file names).
pub(super) fn read_process(value: &YamlNode, sink: &mut DiagnosticSink) -> Option<Located<String>> {
    let YamlValue::String(name) = &value.value else {
        let message = format!("`process` should be a process name, found {}", value.value.kind_name());
        sink.error(DiagnosticKind::InvalidValue, value.pos, message, Some("write `process: NAME`".into()));
        return None;
    };
    let mut chars = name.chars();
    let first_ok = chars.next().is_some_and(|c| c.is_ascii_lowercase() || c.is_ascii_digit());
    let rest_ok = chars.all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-');
    if !(first_ok && rest_ok && name.len() <= 48) {
        let hint = "process names are up to 48 lowercase letters, digits, `_` and `-`".to_string();
        sink.error(DiagnosticKind::InvalidValue, value.pos, format!("invalid process name `{name}`"), Some(hint));
        return None;
    }
    Some(Located { value: name.clone(), pos: value.pos })
}

/// `restart: never | on-failure | always`, or a mapping
/// `{ policy, max_restarts, window_s, backoff_ms, max_backoff_ms }` (defaults: 5 restarts per
/// 60 s, back-off from 100 ms doubling up to 5000 ms).
pub(super) fn read_restart(value: &YamlNode, sink: &mut DiagnosticSink) -> Option<Located<RestartPolicy>> {
    let policy = match &value.value {
        YamlValue::String(name) => policy_by_name(name, value, sink)?,
        YamlValue::Map(_) => read_restart_map(value, sink)?,
        other => {
            let message = format!("`restart` should be a policy name or a mapping, found {}", other.kind_name());
            let hint = format!("write `restart: on-failure` (one of {})", nearest::quoted_list(&RestartPolicy::NAMES));
            sink.error(DiagnosticKind::InvalidValue, value.pos, message, Some(hint));
            return None;
        }
    };
    Some(Located { value: policy, pos: value.pos })
}

fn policy_by_name(name: &str, at: &YamlNode, sink: &mut DiagnosticSink) -> Option<RestartPolicy> {
    let policy = RestartPolicy::parse(name);
    if policy.is_none() {
        let hint = nearest::suggestion(name, RestartPolicy::NAMES.iter().copied(), "restart policies", "");
        sink.error(DiagnosticKind::InvalidValue, at.pos, format!("unknown restart policy `{name}`"), Some(hint));
    }
    policy
}

fn read_restart_map(value: &YamlNode, sink: &mut DiagnosticSink) -> Option<RestartPolicy> {
    let entries = value.as_map()?;
    let mut name = None;
    let defaults = RestartPolicy::on_failure();
    let RestartPolicy::OnFailure { mut max_restarts, mut window, mut backoff } = defaults else { return None };
    let mut ok = true;
    for (key, field) in entries {
        let Some(key_text) = key.as_str() else {
            let message = format!("expected a field name as key in `restart`, found {}", key.value.kind_name());
            let hint = format!("`restart` has the fields {}", nearest::quoted_list(RESTART_FIELDS));
            sink.error(DiagnosticKind::InvalidValue, key.pos, message, Some(hint));
            ok = false;
            continue;
        };
        let parsed = match key_text {
            "policy" => {
                match &field.value {
                    YamlValue::String(text) => name = policy_by_name(text, field, sink).map(|p| p.name()),
                    _ => {
                        let hint = format!("one of {}", nearest::quoted_list(&RestartPolicy::NAMES));
                        sink.error(
                            DiagnosticKind::InvalidValue,
                            field.pos,
                            "`restart.policy` should be a string",
                            Some(hint),
                        );
                        ok = false;
                    }
                }
                continue;
            }
            "max_restarts" => {
                bounded(field, key_text, 0.0, f64::from(MAX_RESTARTS), "", true, sink).map(|v| max_restarts = v as u32)
            }
            "window_s" => {
                let (min, max) = (MIN_RESTART_WINDOW.as_secs_f64(), MAX_RESTART_WINDOW.as_secs_f64());
                bounded(field, key_text, min, max, " s", false, sink).map(|v| window = Duration::from_secs_f64(v))
            }
            "backoff_ms" => bounded(field, key_text, 0.0, MAX_BACKOFF.as_secs_f64() * 1e3, " ms", false, sink)
                .map(|v| backoff.initial = Duration::from_secs_f64(v / 1e3)),
            "max_backoff_ms" => bounded(field, key_text, 0.0, MAX_BACKOFF.as_secs_f64() * 1e3, " ms", false, sink)
                .map(|v| backoff.max = Duration::from_secs_f64(v / 1e3)),
            other => {
                let message = format!("unknown field `{other}` in `restart`");
                let hint = nearest::suggestion(other, RESTART_FIELDS.iter().copied(), "valid fields", "");
                sink.error(DiagnosticKind::UnknownField, key.pos, message, Some(hint));
                None
            }
        };
        ok &= parsed.is_some();
    }
    let Some(name) = name else {
        if ok {
            let hint = format!("add `policy:` (one of {})", nearest::quoted_list(&RestartPolicy::NAMES));
            sink.error(DiagnosticKind::MissingField, value.pos, "`restart` is missing field `policy`", Some(hint));
        }
        return None;
    };
    if backoff.max < backoff.initial {
        backoff.max = backoff.initial;
    }
    ok.then_some(match name {
        "never" => RestartPolicy::Never,
        "always" => RestartPolicy::Always { backoff },
        _ => RestartPolicy::OnFailure { max_restarts, window, backoff },
    })
}

/// A number field of `restart:` within `min..=max` (a whole number when `whole`), or a reported
/// problem. The bounds keep every duration made from it representable.
fn bounded(
    field: &YamlNode,
    key: &str,
    min: f64,
    max: f64,
    unit: &str,
    whole: bool,
    sink: &mut DiagnosticSink,
) -> Option<f64> {
    let v = match field.value {
        YamlValue::Int(v) => Some(v as f64),
        YamlValue::Float(v) if !whole || v.fract() == 0.0 => Some(v),
        _ => None,
    };
    if let Some(v) = v.filter(|v| v.is_finite() && (min..=max).contains(v)) {
        return Some(v);
    }
    let what = if whole { "an integer" } else { "a number" };
    let found = field.shown();
    let message = format!("`restart.{key}` should be {what} from {min} to {max}{unit}, found {found}");
    let hint = match key {
        "max_restarts" => "restarts allowed within `window_s` before the process stays down",
        "window_s" => "the window (s) over which `max_restarts` is counted",
        "backoff_ms" => "the wait (ms) before the first restart; it doubles up to `max_backoff_ms`",
        _ => "the longest wait (ms) between restarts",
    };
    sink.error(DiagnosticKind::InvalidValue, field.pos, message, Some(hint.to_string()));
    None
}

/// `restart:` needs a `process:`, and the nodes of one process name the same policy (or none).
pub(super) fn check_groups(nodes: &[NodeDoc], sink: &mut DiagnosticSink) {
    for node in nodes {
        if let (Some(restart), None) = (&node.restart, &node.process) {
            let message = format!("node `{}` has `restart:` but no `process:`", node.id.value);
            let hint = "a restart policy applies to an OS process: add `process: NAME` to this node".to_string();
            sink.error(DiagnosticKind::InvalidValue, restart.pos, message, Some(hint));
        }
    }
    for (i, node) in nodes.iter().enumerate() {
        let (Some(process), Some(restart)) = (&node.process, &node.restart) else { continue };
        let earlier = nodes[..i].iter().find(|other| {
            other.process.as_ref().is_some_and(|p| p.value == process.value)
                && other.restart.as_ref().is_some_and(|r| r.value != restart.value)
        });
        if let Some(other) = earlier {
            let message = format!(
                "nodes `{}` and `{}` share process `{}` but not its restart policy",
                other.id.value, node.id.value, process.value
            );
            let hint =
                "the policy belongs to the process: give every node of it the same `restart:`, or only one".to_string();
            sink.error(DiagnosticKind::InvalidValue, restart.pos, message, Some(hint));
        }
    }
}

/// The policy of `process`: the one any of its nodes names, `never` if none does.
pub(super) fn policy_of(nodes: &[NodeDoc], process: &str) -> RestartPolicy {
    nodes
        .iter()
        .filter(|n| n.process.as_ref().is_some_and(|p| p.value == process))
        .find_map(|n| n.restart.as_ref().map(|r| r.value))
        .unwrap_or_default()
}
