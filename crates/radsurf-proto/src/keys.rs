//! Every Zenoh key expression of radsurf, built here and nowhere else.
//!
//! | key expression | what |
//! | --- | --- |
//! | `radsurf/<swarm>/state/<id>` | a robot's periodic state |
//! | `radsurf/<swarm>/records/<id>` | batches of records a robot publishes |
//! | `radsurf/<swarm>/alive/<id>` | a robot's liveliness token |
//! | `radsurf/<swarm>/query/records/<id>` | a robot's queryable serving records by range |
//! | `radsurf/<swarm>/query/snapshot/<id>` | a robot's queryable serving its map snapshot |
//! | `radsurf/<swarm>/command` | signed operator commands |
//! | `radsurf/<swarm>/plan/<id>` | plans a robot spreads to its peers |
//! | `radsurf/<swarm>/request/<id>` | a robot's anti-entropy requests (answered on `records`) |

use thiserror::Error;

/// A swarm name that cannot be part of a key expression.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("swarm name `{0}` must be 1 to 64 characters of A-Z, a-z, 0-9, `-` or `_`")]
pub struct BadSwarmName(pub String);

/// The key expressions of one swarm.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    /// `radsurf/<swarm>`.
    root: String,
}

impl Keys {
    /// The keys of swarm `name`.
    pub fn new(name: &str) -> Result<Self, BadSwarmName> {
        let ok = !name.is_empty()
            && name.len() <= 64
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if ok {
            Ok(Self {
                root: format!("radsurf/{name}"),
            })
        } else {
            Err(BadSwarmName(name.to_string()))
        }
    }
    /// A robot's state.
    pub fn state(&self, id: u32) -> String {
        format!("{}/state/{id}", self.root)
    }
    /// Every robot's state.
    pub fn all_states(&self) -> String {
        format!("{}/state/*", self.root)
    }
    /// A robot's record batches.
    pub fn records(&self, id: u32) -> String {
        format!("{}/records/{id}", self.root)
    }
    /// Every robot's record batches.
    pub fn all_records(&self) -> String {
        format!("{}/records/*", self.root)
    }
    /// A robot's liveliness token.
    pub fn alive(&self, id: u32) -> String {
        format!("{}/alive/{id}", self.root)
    }
    /// Every liveliness token.
    pub fn all_alive(&self) -> String {
        format!("{}/alive/*", self.root)
    }
    /// A robot's record queryable.
    pub fn record_query(&self, id: u32) -> String {
        format!("{}/query/records/{id}", self.root)
    }
    /// A robot's snapshot queryable.
    pub fn snapshot_query(&self, id: u32) -> String {
        format!("{}/query/snapshot/{id}", self.root)
    }
    /// Every robot's snapshot queryable.
    pub fn all_snapshot_queries(&self) -> String {
        format!("{}/query/snapshot/*", self.root)
    }
    /// Operator commands.
    pub fn command(&self) -> String {
        format!("{}/command", self.root)
    }
    /// A robot's plan announcements.
    pub fn plan(&self, id: u32) -> String {
        format!("{}/plan/{id}", self.root)
    }
    /// Every robot's plan announcements.
    pub fn all_plans(&self) -> String {
        format!("{}/plan/*", self.root)
    }
    /// A robot's anti-entropy requests.
    pub fn requests(&self, id: u32) -> String {
        format!("{}/request/{id}", self.root)
    }
    /// Everything of this swarm.
    pub fn everything(&self) -> String {
        format!("{}/**", self.root)
    }
    /// The robot id at the end of a key expression under this swarm, if any.
    pub fn id_of(&self, key: &str) -> Option<u32> {
        key.strip_prefix(&self.root)?
            .rsplit('/')
            .next()?
            .parse()
            .ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_under_the_swarm() {
        let k = Keys::new("site-7").unwrap();
        assert_eq!(k.state(3), "radsurf/site-7/state/3");
        assert_eq!(k.all_states(), "radsurf/site-7/state/*");
        assert_eq!(k.records(12), "radsurf/site-7/records/12");
        assert_eq!(k.alive(1), "radsurf/site-7/alive/1");
        assert_eq!(k.record_query(2), "radsurf/site-7/query/records/2");
        assert_eq!(k.snapshot_query(2), "radsurf/site-7/query/snapshot/2");
        assert_eq!(k.command(), "radsurf/site-7/command");
        assert_eq!(k.id_of("radsurf/site-7/state/42"), Some(42));
        assert_eq!(k.id_of("radsurf/other/state/42"), None);
        assert_eq!(k.id_of("radsurf/site-7/state/x"), None);
    }

    #[test]
    fn bad_names_are_refused() {
        for bad in ["", "a/b", "a*", "$x", "a b", "x?", &"y".repeat(65)] {
            assert!(Keys::new(bad).is_err(), "{bad}");
        }
    }
}
