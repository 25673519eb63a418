//! The names of the controllers a robot can run (DESIGN.md "Baselines"): the one strategy
//! type that the scenario file, the brain and the command line share. The controllers
//! themselves are the brain's (`radsurf-robot`'s `control` module); this crate holds the
//! names because it is the one crate that both the scenario (`radsurf-sim`) and the brain
//! depend on.

use std::fmt;
use std::str::FromStr;

/// The control strategies a robot can run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Strategy {
    /// Information surfing: gradient ascent on the information still to gain, with the
    /// nearest-unfinished-cell escape when the gradient stagnates.
    Surf,
    /// Boustrophedon lanes half a sensing range apart over the robot's Voronoi cell, then
    /// the nearest unfinished cell.
    Lawnmower,
    /// Coverage control with uniform density (go to the cell's centroid), then hold.
    Lloyd,
    /// Uniform random waypoints in the region.
    Random,
}

impl Strategy {
    /// Every strategy, in a fixed order.
    pub const ALL: [Strategy; 4] = [
        Strategy::Surf,
        Strategy::Lawnmower,
        Strategy::Lloyd,
        Strategy::Random,
    ];

    /// The name used in scenario files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Strategy::Surf => "surf",
            Strategy::Lawnmower => "lawnmower",
            Strategy::Lloyd => "lloyd",
            Strategy::Random => "random",
        }
    }
}

impl fmt::Display for Strategy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is no strategy's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown strategy `{0}` (expected surf, lawnmower, lloyd or random)")]
pub struct UnknownStrategy(pub String);

impl FromStr for Strategy {
    type Err = UnknownStrategy;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Strategy::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| UnknownStrategy(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_strangers_are_refused() {
        for k in Strategy::ALL {
            assert_eq!(k.name().parse::<Strategy>(), Ok(k));
            assert_eq!(k.to_string(), k.name());
        }
        let e = "sweep".parse::<Strategy>().unwrap_err();
        assert!(e.to_string().contains("`sweep`"), "{e}");
    }
}
