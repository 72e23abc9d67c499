//! Typed tokens: a token of one table can't be used to look up another.

use std::fmt;
use std::hash::{Hash, Hasher};
use std::marker::PhantomData;

use serde::de::{Deserialize, Deserializer, Error as _};

/// A record's token in table `T` (32 hex characters in nuScenes, 64 in Lyft;
/// any non-empty string is accepted).
pub struct Token<T> {
    value: Box<str>,
    table: PhantomData<fn() -> T>,
}

impl<T> Token<T> {
    /// A token of table `T` with this text (not checked: any string is taken).
    pub fn new(value: impl Into<Box<str>>) -> Self {
        Token {
            value: value.into(),
            table: PhantomData,
        }
    }
    /// The token's text.
    pub fn as_str(&self) -> &str {
        &self.value
    }
}

impl<T> Clone for Token<T> {
    fn clone(&self) -> Self {
        Token::new(self.value.clone())
    }
}
impl<T> PartialEq for Token<T> {
    fn eq(&self, other: &Self) -> bool {
        self.value == other.value
    }
}
impl<T> Eq for Token<T> {}
impl<T> PartialOrd for Token<T> {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl<T> Ord for Token<T> {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.value.cmp(&other.value)
    }
}
impl<T> Hash for Token<T> {
    fn hash<H: Hasher>(&self, state: &mut H) {
        self.value.hash(state)
    }
}
impl<T> std::borrow::Borrow<str> for Token<T> {
    fn borrow(&self) -> &str {
        &self.value
    }
}
impl<T> fmt::Debug for Token<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.value)
    }
}
impl<T> fmt::Display for Token<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.value)
    }
}

impl<'de, T> Deserialize<'de> for Token<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        if s.is_empty() {
            return Err(D::Error::custom("empty token where a token is required"));
        }
        Ok(Token::new(s))
    }
}

/// A link that may be absent: nuScenes writes `""` for "none" (prev/next,
/// unknown visibility).
pub fn optional_token<'de, D: Deserializer<'de>, T>(d: D) -> Result<Option<Token<T>>, D::Error> {
    let s = String::deserialize(d)?;
    Ok(if s.is_empty() {
        None
    } else {
        Some(Token::new(s))
    })
}
