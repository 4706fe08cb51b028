//! The server's access token: a shared secret that every client sends in its `hello`.
//!
//! It keeps clients that do not know the token from using the server (and its CPU); it does
//! not encrypt anything: on an untrusted network the token and all traffic can be read (and
//! the connection taken over) by anyone on the path, so use an SSH tunnel or WireGuard there.
//! zeromq 0.7 implements neither CURVE nor PLAIN (it only parses the mechanism names), so
//! the token lives in the protocol, and peers announcing a mechanism other than NULL are
//! closed by the TCP guard of [`super::transport`].

use std::fmt;
use std::path::Path;

use subtle::ConstantTimeEq;

/// Environment variable holding the token when no `--token-file` is given.
pub const TOKEN_ENV_VAR: &str = "RIDEGYM_TOKEN";

/// Why a token was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TokenError {
    /// Shorter than [`Token::MIN_LEN`] bytes (after trimming surrounding whitespace).
    #[error(
        "{source_name}: the token has {len} bytes; at least {min} are required (e.g. \
         `openssl rand -hex 32`)",
        min = Token::MIN_LEN
    )]
    TooShort {
        /// Where the token came from (file path or variable name).
        source_name: String,
        /// Its length, bytes.
        len: usize,
    },
    /// The token file could not be read.
    #[error("cannot read token file {path}: {reason}")]
    Unreadable {
        /// The file given.
        path: String,
        /// The I/O error.
        reason: String,
    },
}

/// A shared secret (never printed: `Debug` shows its length only).
#[derive(Clone, PartialEq, Eq)]
pub struct Token(Vec<u8>);

impl Token {
    /// Fewest bytes accepted: 16 random bytes (32 hex digits) make guessing hopeless even at
    /// the server's full request rate.
    pub const MIN_LEN: usize = 16;

    /// The token `text` (surrounding whitespace, such as a file's final newline, removed);
    /// `source_name` names where it came from in errors.
    pub fn new(text: &str, source_name: &str) -> Result<Self, TokenError> {
        let t = text.trim();
        if t.len() < Self::MIN_LEN {
            return Err(TokenError::TooShort {
                source_name: source_name.to_owned(),
                len: t.len(),
            });
        }
        Ok(Self(t.as_bytes().to_vec()))
    }

    /// Reads the token from a file.
    pub fn from_file(path: &Path) -> Result<Self, TokenError> {
        let text = std::fs::read_to_string(path).map_err(|e| TokenError::Unreadable {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::new(&text, &path.display().to_string())
    }

    /// The token of [`TOKEN_ENV_VAR`], if set.
    pub fn from_env() -> Option<Result<Self, TokenError>> {
        let text = std::env::var(TOKEN_ENV_VAR).ok()?;
        Some(Self::new(&text, TOKEN_ENV_VAR))
    }

    /// Whether `given` is this token, compared in constant time (the time taken does not
    /// tell how many leading bytes matched).
    pub fn matches(&self, given: &str) -> bool {
        self.0.as_slice().ct_eq(given.as_bytes()).into()
    }
}

impl fmt::Debug for Token {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Token({} bytes)", self.0.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_matches_only_itself_and_is_never_printed() {
        let t = Token::new("0123456789abcdef0123\n", "test").expect("long enough");
        assert!(t.matches("0123456789abcdef0123"));
        assert!(!t.matches("0123456789abcdef012"));
        assert!(!t.matches("0123456789abcdef0124"));
        assert!(!t.matches(""));
        assert_eq!(format!("{t:?}"), "Token(20 bytes)");
        let short = Token::new(" short ", "RIDEGYM_TOKEN").expect_err("too short");
        assert!(short.to_string().contains("RIDEGYM_TOKEN"), "{short}");
        assert!(short.to_string().contains("5 bytes"), "{short}");
    }
}
