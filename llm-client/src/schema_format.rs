//! `response_format: json_schema` generated from a Rust type, in the form OpenAI's strict mode
//! accepts, plus our own validation of the reply, because servers differ in what they do with
//! it: the llama.cpp server compiles the schema to a grammar but ignores `strict`; vLLM honours
//! `response_format` (but not the removed `guided_json`); older Ollama builds ignore it. So
//! whatever comes back is validated here, against the same schema, before it is used.

use std::marker::PhantomData;

use schemars::JsonSchema;
use serde::de::DeserializeOwned;
use serde_json::{Map, Value};

use crate::{JsonSchemaSpec, ResponseFormat};

/// The `format` values strict mode accepts; schemars writes others (`uint32`, `double`) that
/// only describe the Rust type and would make a strict server refuse the schema.
const STRICT_FORMATS: &[&str] = &["date-time", "time", "date", "duration", "email", "hostname", "ipv4", "ipv6", "uuid"];

/// Keywords strict mode rejects or that mean nothing to a model; they are dropped.
const DROPPED_KEYWORDS: &[&str] = &["$schema", "default", "examples", "title"];

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SchemaError {
    #[error("schema `{name}` cannot be compiled: {reason}")]
    Compile { name: String, reason: String },
}

/// `schema` rewritten to strict-mode rules, recursively: every object lists all its
/// properties as `required` and has `additionalProperties: false` (optional fields stay
/// optional by being nullable, as schemars writes `Option<T>`), `oneOf` becomes `anyOf`, and
/// keywords strict mode rejects are dropped.
pub fn strict_schema(schema: Value) -> Value {
    match schema {
        Value::Object(map) => {
            let mut out = Map::new();
            for (key, value) in map {
                if DROPPED_KEYWORDS.contains(&key.as_str()) {
                    continue;
                }
                if key == "format" && !value.as_str().is_some_and(|f| STRICT_FORMATS.contains(&f)) {
                    continue;
                }
                let key = if key == "oneOf" { "anyOf".to_string() } else { key };
                let value = match key.as_str() {
                    // Maps of sub-schemas: rewrite each, keep the names.
                    "properties" | "$defs" | "definitions" => match value {
                        Value::Object(m) => Value::Object(m.into_iter().map(|(k, v)| (k, strict_schema(v))).collect()),
                        other => other,
                    },
                    // Enumerated constants are data, not schemas.
                    "enum" | "const" | "required" => value,
                    _ => strict_schema(value),
                };
                out.insert(key, value);
            }
            let is_object = out
                .get("type")
                .is_some_and(|t| t == "object" || t.as_array().is_some_and(|a| a.contains(&Value::from("object"))))
                || out.contains_key("properties");
            if is_object {
                let names: Vec<Value> = match out.get("properties") {
                    Some(Value::Object(props)) => props.keys().cloned().map(Value::String).collect(),
                    _ => vec![],
                };
                out.entry("properties").or_insert_with(|| Value::Object(Map::new()));
                out.insert("required".into(), Value::Array(names));
                out.insert("additionalProperties".into(), Value::Bool(false));
            }
            Value::Object(out)
        }
        Value::Array(items) => Value::Array(items.into_iter().map(strict_schema).collect()),
        other => other,
    }
}

/// Where `schema` breaks strict-mode rules (an object that leaves a property out of
/// `required`, or allows additional properties), as JSON pointers; empty when it follows them.
pub fn strict_violations(schema: &Value) -> Vec<String> {
    fn walk(value: &Value, path: &str, out: &mut Vec<String>) {
        match value {
            Value::Object(map) => {
                if let Some(Value::Object(props)) = map.get("properties") {
                    let required: Vec<&str> = map
                        .get("required")
                        .and_then(Value::as_array)
                        .map(|r| r.iter().filter_map(Value::as_str).collect())
                        .unwrap_or_default();
                    for name in props.keys() {
                        if !required.contains(&name.as_str()) {
                            out.push(format!("{path}/properties/{name} is not required"));
                        }
                    }
                    if map.get("additionalProperties") != Some(&Value::Bool(false)) {
                        out.push(format!("{path} allows additional properties"));
                    }
                }
                if map.contains_key("oneOf") {
                    out.push(format!("{path} uses oneOf"));
                }
                for (key, child) in map {
                    if key != "enum" && key != "const" {
                        walk(child, &format!("{path}/{key}"), out);
                    }
                }
            }
            Value::Array(items) => {
                for (i, child) in items.iter().enumerate() {
                    walk(child, &format!("{path}/{i}"), out);
                }
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk(schema, "#", &mut out);
    out
}

/// The structured reply format for type `T`: its strict JSON schema, the `response_format`
/// that carries it, and a validator for what comes back.
pub struct StructuredFormat<T> {
    name: String,
    schema: Value,
    validator: jsonschema::Validator,
    _type: PhantomData<fn() -> T>,
}

impl<T: JsonSchema + DeserializeOwned> StructuredFormat<T> {
    /// The format for `T` under `name` (`^[a-zA-Z0-9_-]{1,64}$`, as OpenAI requires).
    pub fn new(name: &str) -> Result<StructuredFormat<T>, SchemaError> {
        let generated = serde_json::to_value(schemars::schema_for!(T))
            .map_err(|e| SchemaError::Compile { name: name.to_string(), reason: e.to_string() })?;
        StructuredFormat::from_schema(name, generated)
    }
}

impl<T: DeserializeOwned> StructuredFormat<T> {
    /// The format from a schema written by hand (a file a graph names); rewritten to strict rules.
    pub fn from_schema(name: &str, schema: Value) -> Result<StructuredFormat<T>, SchemaError> {
        let schema = strict_schema(schema);
        let validator = jsonschema::validator_for(&schema)
            .map_err(|e| SchemaError::Compile { name: name.to_string(), reason: e.to_string() })?;
        Ok(StructuredFormat { name: name.to_string(), schema, validator, _type: PhantomData })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn schema(&self) -> &Value {
        &self.schema
    }

    /// `response_format: {type: json_schema, json_schema: {name, strict: true, schema}}`.
    pub fn response_format(&self) -> ResponseFormat {
        ResponseFormat::JsonSchema {
            json_schema: JsonSchemaSpec { name: self.name.clone(), strict: true, schema: self.schema.clone() },
        }
    }

    /// A sentence for the system prompt that states the schema, for servers that ignore
    /// `response_format` altogether.
    pub fn instruction(&self) -> String {
        format!(
            "Reply with one JSON object only, no prose and no code fences, that validates against this JSON schema: {}",
            self.schema
        )
    }

    /// Every way `value` fails the schema, as `path: message` lines; empty when it validates.
    pub fn violations(&self, value: &Value) -> Vec<String> {
        self.validator
            .iter_errors(value)
            .map(|e| {
                let path = e.instance_path().to_string();
                format!("{}: {e}", if path.is_empty() { "/".to_string() } else { path })
            })
            .collect()
    }

    /// `value` checked against the schema, then decoded as `T`.
    pub fn decode(&self, value: &Value) -> Result<T, String> {
        let violations = self.violations(value);
        if !violations.is_empty() {
            return Err(format!("the JSON does not follow schema `{}`: {}", self.name, violations.join("; ")));
        }
        serde_json::from_value(value.clone()).map_err(|e| format!("the JSON does not decode as `{}`: {e}", self.name))
    }
}

#[cfg(test)]
mod tests {
    use schemars::JsonSchema;
    use serde::Deserialize;
    use serde_json::json;

    use super::*;

    #[derive(Debug, Deserialize, JsonSchema, PartialEq)]
    #[allow(dead_code)]
    enum Level {
        Low,
        High,
    }

    #[derive(Debug, Deserialize, JsonSchema, PartialEq)]
    struct Inner {
        id: u32,
        note: Option<String>,
    }

    #[derive(Debug, Deserialize, JsonSchema, PartialEq)]
    struct Outer {
        level: Level,
        items: Vec<Inner>,
        #[serde(default)]
        score: f64,
    }

    #[test]
    fn generated_schema_follows_strict_rules_everywhere() {
        let format = StructuredFormat::<Outer>::new("outer").unwrap();
        assert_eq!(strict_violations(format.schema()), Vec::<String>::new(), "{}", format.schema());
        let raw = serde_json::to_value(schemars::schema_for!(Outer)).unwrap();
        assert!(!strict_violations(&raw).is_empty(), "schemars alone leaves optional fields out of `required`");
        let text = format.schema().to_string();
        assert!(!text.contains("uint32") && !text.contains("$schema"), "{text}");
        let ResponseFormat::JsonSchema { json_schema } = format.response_format() else { panic!("json_schema") };
        assert!(json_schema.strict);
        assert_eq!(json_schema.name, "outer");
    }

    #[test]
    fn valid_reply_decodes_and_bad_ones_name_the_field() {
        let format = StructuredFormat::<Outer>::new("outer").unwrap();
        let good = json!({"level": "High", "items": [{"id": 3, "note": null}], "score": 0.5});
        assert_eq!(
            format.decode(&good).unwrap(),
            Outer { level: Level::High, items: vec![Inner { id: 3, note: None }], score: 0.5 }
        );
        let missing = json!({"level": "High", "items": [{"id": 3}], "score": 0.5});
        let err = format.decode(&missing).unwrap_err();
        assert!(err.contains("/items/0") && err.contains("note"), "{err}");
        let extra = json!({"level": "High", "items": [], "score": 1, "rm -rf": "/"});
        assert!(format.decode(&extra).unwrap_err().contains("rm -rf"));
        let wrong_enum = json!({"level": "Medium", "items": [], "score": 1});
        assert!(format.decode(&wrong_enum).unwrap_err().contains("/level"));
        let negative = json!({"level": "Low", "items": [{"id": -1, "note": "x"}], "score": 1});
        assert!(format.decode(&negative).is_err(), "u32 keeps its minimum 0");
    }

    #[test]
    fn hand_written_schema_is_made_strict_and_one_of_becomes_any_of() {
        let schema = json!({"type": "object", "properties": {"a": {"oneOf": [{"type": "string"}, {"type": "null"}]},
            "b": {"type": "object", "properties": {"c": {"type": "integer", "format": "int64", "default": 1}}}}});
        let strict = strict_schema(schema);
        assert_eq!(strict_violations(&strict), Vec::<String>::new(), "{strict}");
        assert!(strict["properties"]["a"].get("anyOf").is_some());
        assert!(strict["properties"]["b"]["properties"]["c"].get("format").is_none());
    }
}
