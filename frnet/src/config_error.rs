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
    pub fn key(key: impl Into<String>, reason: impl std::fmt::Display) -> Self {
        Self::Key { key: key.into(), reason: reason.to_string() }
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
    }
}
