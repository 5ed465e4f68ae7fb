//! The API key: read only from the environment variable a graph names, sent only in the
//! `Authorization` header, never printed.

use crate::LlmError;

/// A bearer token. It has no `Display` and no `Serialize`; `Debug` prints `ApiKey(<redacted>)`,
/// so a key cannot reach a log line, an error or a cassette by formatting.
#[derive(Clone)]
pub struct ApiKey(String);

impl ApiKey {
    /// The key in environment variable `var`. An empty variable name means "no key" (local
    /// servers); a named variable that is unset or empty is an error naming the variable only.
    pub fn from_env(var: &str) -> Result<Option<ApiKey>, LlmError> {
        let var = var.trim();
        if var.is_empty() {
            return Ok(None);
        }
        match std::env::var(var) {
            Ok(value) if !value.trim().is_empty() => Ok(Some(ApiKey(value.trim().to_string()))),
            _ => Err(LlmError::MissingKey { var: var.to_string() }),
        }
    }

    pub(crate) fn authorization(&self) -> String {
        format!("Bearer {}", self.0)
    }

    /// `text` with every occurrence of the key replaced: for server text (an error message
    /// that echoes the key) before it goes into an error or a log.
    pub fn scrub(&self, text: &str) -> String {
        if self.0.is_empty() { text.to_string() } else { text.replace(&self.0, "<redacted>") }
    }
}

impl std::fmt::Debug for ApiKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ApiKey(<redacted>)")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn debug_and_scrub_hide_the_key() {
        let key = ApiKey("sk-unit-test-secret".into());
        assert_eq!(format!("{key:?}"), "ApiKey(<redacted>)");
        assert_eq!(key.scrub("bad key sk-unit-test-secret here"), "bad key <redacted> here");
        assert!(ApiKey::from_env("").unwrap().is_none());
        let missing = ApiKey::from_env("CELLFLOW_LLM_UNIT_TEST_UNSET_VARIABLE").unwrap_err();
        assert!(missing.to_string().contains("CELLFLOW_LLM_UNIT_TEST_UNSET_VARIABLE"));
    }
}
