//! Secrets out of what a recording keeps: the graph file's text, parameters and overrides.
//!
//! A value is a secret when its key names one (`api_key`, `key`, `token`, `secret`, `password`,
//! as a whole word of a snake- or kebab-case name: `openai_api_key`, `auth-token`) or when it
//! is read from the environment (`${VAR}`, `env:VAR`). Redaction replaces the value in the text
//! where the YAML parser says it is, so comments, layout and every other value stay as written.

use super::yaml_tree::{self, YamlNode, YamlValue};

/// What a redacted value reads as.
pub const REDACTED: &str = "\"<redacted>\"";

const SECRET_WORDS: [&str; 6] = ["key", "apikey", "token", "secret", "password", "passwd"];

/// True for a parameter (or key) name that holds a secret.
pub fn is_secret_name(name: &str) -> bool {
    let lower = name.to_ascii_lowercase();
    let words: Vec<&str> = lower.split(['_', '-', '.']).collect();
    words.iter().any(|w| SECRET_WORDS.contains(w)) || words.windows(2).any(|w| w[0] == "api" && w[1] == "key")
}

/// True for a value taken from the environment.
pub fn is_from_env(value: &str) -> bool {
    let v = value.trim();
    (v.starts_with("${") && v.ends_with('}')) || v.starts_with("env:")
}

/// `text` with every secret value replaced by [`REDACTED`]. A file that does not parse is
/// redacted line by line: any line with a secret-looking key loses everything after it.
pub fn redact_graph_text(text: &str) -> String {
    let Ok(tree) = yaml_tree::parse(text) else {
        return text
            .lines()
            .map(|line| match line.split_once(':') {
                Some((key, _)) if is_secret_name(key.trim().trim_start_matches(['-', '{', ' '])) => {
                    format!("{key}: {REDACTED}")
                }
                _ => line.to_string(),
            })
            .collect::<Vec<_>>()
            .join("\n");
    };
    let mut spans = Vec::new();
    collect(&tree, false, &mut spans);
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    // Right to left within a line, so earlier columns stay valid.
    spans.sort_by(|a, b| (b.0, b.1).cmp(&(a.0, a.1)));
    for (line, column, len) in spans {
        let Some(text) = lines.get_mut(line.saturating_sub(1) as usize) else { continue };
        let chars: Vec<char> = text.chars().collect();
        let start = (column.saturating_sub(1) as usize).min(chars.len());
        let end = (start + len as usize).min(chars.len());
        *text = chars[..start].iter().collect::<String>() + REDACTED + &chars[end..].iter().collect::<String>();
    }
    let mut out = lines.join("\n");
    if text.ends_with('\n') {
        out.push('\n');
    }
    out
}

/// (line, column, length) of every scalar to redact under `node`.
fn collect(node: &YamlNode, secret: bool, spans: &mut Vec<(u32, u32, u32)>) {
    match &node.value {
        YamlValue::Map(entries) => {
            for (key, value) in entries {
                let named = key.key_text().is_some_and(|k| is_secret_name(&k));
                collect(value, secret || named, spans);
            }
        }
        YamlValue::Seq(items) => items.iter().for_each(|item| collect(item, secret, spans)),
        YamlValue::String(s) if (secret || is_from_env(s)) && node.pos.len > 0 => {
            spans.push((node.pos.line, node.pos.column, node.pos.len))
        }
        YamlValue::Int(_) | YamlValue::Float(_) | YamlValue::Bool(_) if secret && node.pos.len > 0 => {
            spans.push((node.pos.line, node.pos.column, node.pos.len))
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn secret_names_are_whole_words() {
        for name in ["api_key", "apikey", "openai_api_key", "key", "token", "auth-token", "client_secret", "password"] {
            assert!(is_secret_name(name), "{name}");
        }
        for name in ["keyframe_interval", "monkey", "tokens_per_second_max", "path", "voxel"] {
            assert!(!is_secret_name(name), "{name}");
        }
        assert!(is_from_env("${OPENAI_KEY}") && is_from_env("env:HF_TOKEN") && !is_from_env("data/${x}/y"));
    }

    #[test]
    fn graph_text_keeps_everything_but_the_secrets() {
        let text = "graph: g\n# the planner\nnodes:\n  llm:\n    op: llm/chat\n    params: { model: m, api_key: sk-live-123, base: \"${BASE_URL}\" }\n  b:\n    op: x/y\n    params:\n      token: 'abc def'\n      keyframe_interval: 5\n";
        let out = redact_graph_text(text);
        assert!(!out.contains("sk-live-123") && !out.contains("abc def") && !out.contains("BASE_URL"), "{out}");
        assert!(out.contains("# the planner") && out.contains("model: m") && out.contains("keyframe_interval: 5"));
        assert_eq!(out.matches(REDACTED).count(), 3, "{out}");
        assert_eq!(out.lines().count(), text.lines().count());
    }
}
