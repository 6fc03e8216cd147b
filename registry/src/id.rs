//! Env ids with Gymnasium's grammar `[namespace/]name-vN` (`ENV_ID_RE` in
//! `gymnasium/envs/registration.py`), except that the version is required: an id without one
//! would silently pick whatever version is newest, and runs must name exactly what they used.

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

/// A parsed env id, e.g. `antmaze-medium-v0` or `mylab/antmaze-corridor-v2`.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct EnvId {
    namespace: Option<String>,
    name: String,
    version: u32,
}

/// Why a string is not an env id.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
pub enum EnvIdError {
    #[error("the env id is empty; ids have the form `[namespace/]name-vN`, e.g. `antmaze-medium-v0`")]
    Empty,
    #[error("env id `{id}` has no version: ids have the form `[namespace/]name-vN`, e.g. `{id}-v0`")]
    MissingVersion { id: String },
    #[error(
        "env id `{id}` has {character:?} at column {column}; names and namespaces use ASCII letters, \
         digits, '_', '-', '.' and ':', and at most one '/' separates the namespace"
    )]
    BadCharacter { id: String, character: char, column: usize },
    #[error("env id `{id}` has an empty {part}; ids have the form `[namespace/]name-vN`")]
    EmptyPart { id: String, part: &'static str },
    #[error("env id `{id}` has version `v{version}`; versions are whole numbers below 2^32 without leading zeros")]
    BadVersion { id: String, version: String },
}

impl EnvId {
    pub fn namespace(&self) -> Option<&str> {
        self.namespace.as_deref()
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn version(&self) -> u32 {
        self.version
    }
}

impl fmt::Display for EnvId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(ns) = &self.namespace {
            write!(f, "{ns}/")?;
        }
        write!(f, "{}-v{}", self.name, self.version)
    }
}

fn is_id_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | ':')
}

impl FromStr for EnvId {
    type Err = EnvIdError;

    fn from_str(id: &str) -> Result<EnvId, EnvIdError> {
        if id.is_empty() {
            return Err(EnvIdError::Empty);
        }
        let owned = || id.to_string();
        let (namespace, rest) = match id.split_once('/') {
            Some((ns, rest)) => (Some(ns), rest),
            None => (None, id),
        };
        let namespace_len = namespace.map_or(0, |ns| ns.chars().count() + 1);
        let bad = namespace
            .into_iter()
            .flat_map(|ns| ns.chars().enumerate())
            .chain(rest.chars().enumerate().map(|(k, c)| (k + namespace_len, c)))
            .find(|&(_, c)| !is_id_char(c));
        if let Some((k, character)) = bad {
            return Err(EnvIdError::BadCharacter { id: owned(), character, column: k + 1 });
        }
        if namespace == Some("") {
            return Err(EnvIdError::EmptyPart { id: owned(), part: "namespace" });
        }
        let (name, version) = rest
            .rsplit_once("-v")
            .filter(|(_, v)| !v.is_empty() && v.chars().all(|c| c.is_ascii_digit()))
            .ok_or_else(|| EnvIdError::MissingVersion { id: owned() })?;
        if name.is_empty() {
            return Err(EnvIdError::EmptyPart { id: owned(), part: "name" });
        }
        // `v01` would print back as `v1`: reject it so every id round-trips exactly.
        let number = version
            .parse::<u32>()
            .ok()
            .filter(|n| n.to_string() == version)
            .ok_or_else(|| EnvIdError::BadVersion { id: owned(), version: version.to_string() })?;
        Ok(EnvId { namespace: namespace.map(str::to_string), name: name.to_string(), version: number })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_round_trip() {
        for text in ["antmaze-medium-v0", "random-antmaze-ultra-v0", "mylab/antmaze-my_maze-v12", "a:b.c-v3"] {
            let id: EnvId = text.parse().unwrap();
            assert_eq!(id.to_string(), text);
        }
        let id: EnvId = "mylab/antmaze-large-play-v2".parse().unwrap();
        assert_eq!((id.namespace(), id.name(), id.version()), (Some("mylab"), "antmaze-large-play", 2));
        // The version is the last `-vN`, as in Gymnasium's non-greedy name match.
        let id: EnvId = "maze-v1-v2".parse().unwrap();
        assert_eq!((id.name(), id.version()), ("maze-v1", 2));
    }

    #[test]
    fn bad_ids_say_what_is_wrong() {
        assert_eq!("".parse::<EnvId>(), Err(EnvIdError::Empty));
        let e = "antmaze-medium".parse::<EnvId>().unwrap_err();
        assert_eq!(e, EnvIdError::MissingVersion { id: "antmaze-medium".into() });
        assert!(e.to_string().contains("`antmaze-medium-v0`"), "{e}");
        assert!(matches!("antmaze-medium-vx".parse::<EnvId>(), Err(EnvIdError::MissingVersion { .. })));
        assert_eq!("antmaze medium-v0".parse::<EnvId>(), Err(EnvIdError::BadCharacter { id: "antmaze medium-v0".into(), character: ' ', column: 8 }));
        assert_eq!("a/b/c-v0".parse::<EnvId>(), Err(EnvIdError::BadCharacter { id: "a/b/c-v0".into(), character: '/', column: 4 }));
        assert!(matches!("/maze-v0".parse::<EnvId>(), Err(EnvIdError::EmptyPart { part: "namespace", .. })));
        assert!(matches!("-v0".parse::<EnvId>(), Err(EnvIdError::EmptyPart { part: "name", .. })));
        assert!(matches!("maze-v01".parse::<EnvId>(), Err(EnvIdError::BadVersion { .. })));
        assert!(matches!("maze-v99999999999".parse::<EnvId>(), Err(EnvIdError::BadVersion { .. })));
    }
}
