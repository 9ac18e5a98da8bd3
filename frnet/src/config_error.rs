//! The one error of configuration: which key (a dotted path as the file writes it) is wrong and
//! why, optionally inside which file, so a message reads `run.toml: loop.steps: must be at least
//! 1` and a caller can still ask for the key.

/// A run file, or one section of it, that cannot run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConfigError {
    /// A key's value is wrong (or a key is missing, or two keys conflict).
    #[error("{key}: {reason}")]
    Key { key: String, reason: String },
    /// The text does not parse or type: toml's message, with the line where it has one.
    #[error("{0}")]
    Toml(String),
    /// An error inside file (or document) `origin`. The inner error is part of the message and
    /// not a `source()`, so a chain printer (anyhow's `{:#}`) does not print it twice.
    #[error("{origin}: {inner}")]
    In { origin: String, inner: Box<ConfigError> },
}

impl ConfigError {
    /// A key's error; control characters of a value the reason quotes are escaped, so the
    /// message stays on one line (a TOML string may hold a newline; found by fuzzing).
    pub fn key(key: impl Into<String>, reason: impl std::fmt::Display) -> Self {
        Self::Key { key: printable(&key.into()), reason: printable(&reason.to_string()) }
    }

    /// toml's message (already on one line but for what it quotes of the file).
    pub fn toml(message: &str) -> Self {
        Self::Toml(printable(message))
    }

    /// The same error inside `origin` (a file name).
    pub fn within(self, origin: impl Into<String>) -> Self {
        Self::In { origin: origin.into(), inner: Box::new(self) }
    }

    /// The key at fault, if the error names one.
    pub fn key_name(&self) -> Option<&str> {
        match self {
            Self::Key { key, .. } => Some(key),
            Self::In { inner, .. } => inner.key_name(),
            Self::Toml(_) => None,
        }
    }
}

/// `text` with its control characters escaped (`\n` for a newline), so it prints on one line.
pub fn printable(text: &str) -> String {
    if !text.chars().any(char::is_control) {
        return text.to_string();
    }
    text.chars()
        .map(|c| if c.is_control() { c.escape_default().to_string() } else { c.to_string() })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_and_keys() {
        let e = ConfigError::key("loop.steps", "must be at least 1").within("run.toml");
        assert_eq!(e.to_string(), "run.toml: loop.steps: must be at least 1");
        assert_eq!(e.key_name(), Some("loop.steps"));
        assert!(std::error::Error::source(&e).is_none(), "the message holds the inner error once");
        assert_eq!(ConfigError::Toml("line 3: bad".into()).key_name(), None);
        // A quoted value with a newline stays on one line.
        let e = ConfigError::key("dataset.synthetic", "unknown profile 'a\nb'");
        assert_eq!(e.to_string(), "dataset.synthetic: unknown profile 'a\\nb'");
        assert_eq!(ConfigError::toml("unknown variant `x\ry`").to_string(), "unknown variant `x\\ry`");
    }
}
