//! Every Zenoh key expression of radsurf, built here and nowhere else.
//!
//! | key expression | what |
//! | --- | --- |
//! | `radsurf/<swarm>/state/<id>` | a robot's periodic state |
//! | `radsurf/<swarm>/records/<id>` | batches of records a robot publishes |
//! | `radsurf/<swarm>/alive/<id>` | a robot's liveliness token |
//! | `radsurf/<swarm>/query/snapshot/<id>` | a robot's queryable serving its map snapshot |
//! | `radsurf/<swarm>/query/stats/<id>` | a daemon's queryable serving its telemetry |
//! | `radsurf/<swarm>/command` | signed operator commands |
//! | `radsurf/<swarm>/plan/<id>` | plans a robot spreads to its peers |
//! | `radsurf/<swarm>/request/<id>` | a robot's anti-entropy requests (answered on `records`) |
//!
//! [`Keys::parse`] reads a key expression back into a [`Key`], so that no other module
//! splits key strings.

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
    /// A robot's snapshot queryable.
    pub fn snapshot_query(&self, id: u32) -> String {
        format!("{}/query/snapshot/{id}", self.root)
    }
    /// A daemon's telemetry queryable.
    pub fn stats_query(&self, id: u32) -> String {
        format!("{}/query/stats/{id}", self.root)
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
    /// What a key expression of this swarm names; `None` for another swarm's keys and for
    /// anything no function above builds.
    pub fn parse(&self, key: &str) -> Option<Key> {
        let rest = key.strip_prefix(&self.root)?.strip_prefix('/')?;
        if rest == "command" {
            return Some(Key::Command);
        }
        let (kind, id) = rest.rsplit_once('/')?;
        // Only canonical decimal ids: `state/07` is not a key this module builds.
        let id: u32 = id.parse().ok().filter(|n: &u32| n.to_string() == id)?;
        Some(match kind {
            "state" => Key::State(id),
            "records" => Key::Records(id),
            "request" => Key::Request(id),
            "plan" => Key::Plan(id),
            "alive" => Key::Alive(id),
            "query/snapshot" => Key::SnapshotQuery(id),
            "query/stats" => Key::StatsQuery(id),
            _ => return None,
        })
    }
}

/// A key expression of a swarm, parsed (see [`Keys::parse`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    /// `state/<id>`.
    State(u32),
    /// `records/<id>`.
    Records(u32),
    /// `request/<id>`.
    Request(u32),
    /// `plan/<id>`.
    Plan(u32),
    /// `alive/<id>`.
    Alive(u32),
    /// `query/snapshot/<id>`.
    SnapshotQuery(u32),
    /// `query/stats/<id>`.
    StatsQuery(u32),
    /// `command`.
    Command,
}

impl Key {
    /// The robot the key belongs to (`None` for operator commands).
    pub fn robot(self) -> Option<u32> {
        match self {
            Key::State(id)
            | Key::Records(id)
            | Key::Request(id)
            | Key::Plan(id)
            | Key::Alive(id)
            | Key::SnapshotQuery(id)
            | Key::StatsQuery(id) => Some(id),
            Key::Command => None,
        }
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
        assert_eq!(k.snapshot_query(2), "radsurf/site-7/query/snapshot/2");
        assert_eq!(k.stats_query(2), "radsurf/site-7/query/stats/2");
        assert_eq!(k.command(), "radsurf/site-7/command");
    }

    #[test]
    fn every_key_built_parses_back() {
        let k = Keys::new("site-7").unwrap();
        for id in [0, 1, 42, u32::MAX] {
            assert_eq!(k.parse(&k.state(id)), Some(Key::State(id)));
            assert_eq!(k.parse(&k.records(id)), Some(Key::Records(id)));
            assert_eq!(k.parse(&k.requests(id)), Some(Key::Request(id)));
            assert_eq!(k.parse(&k.plan(id)), Some(Key::Plan(id)));
            assert_eq!(k.parse(&k.alive(id)), Some(Key::Alive(id)));
            assert_eq!(k.parse(&k.snapshot_query(id)), Some(Key::SnapshotQuery(id)));
            assert_eq!(k.parse(&k.stats_query(id)), Some(Key::StatsQuery(id)));
            assert_eq!(k.parse(&k.state(id)).and_then(Key::robot), Some(id));
        }
        assert_eq!(k.parse(&k.command()), Some(Key::Command));
        assert_eq!(Key::Command.robot(), None);
    }

    #[test]
    fn strangers_do_not_parse() {
        let k = Keys::new("site-7").unwrap();
        for bad in [
            "radsurf/other/state/42",
            "radsurf/site-7x/state/42",
            "radsurf/site-7/state/x",
            "radsurf/site-7/state/07",
            "radsurf/site-7/state/-1",
            "radsurf/site-7/state/4294967296",
            "radsurf/site-7/weather/3",
            "radsurf/site-7/query/records/3",
            "radsurf/site-7/commands",
            "radsurf/site-7",
            "",
        ] {
            assert_eq!(k.parse(bad), None, "{bad}");
        }
    }

    #[test]
    fn bad_names_are_refused() {
        for bad in ["", "a/b", "a*", "$x", "a b", "x?", &"y".repeat(65)] {
            assert!(Keys::new(bad).is_err(), "{bad}");
        }
    }
}
