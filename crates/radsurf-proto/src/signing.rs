//! Operator commands signed with HMAC-SHA256 under the swarm key, with an issue time and a
//! unique id; robots reject unsigned, badly signed, stale, future and replayed commands.

use crate::{encode, Command};
use hmac::{Hmac, Mac};
use serde::{Deserialize, Serialize};
use sha2::Sha256;
use std::collections::BTreeMap;
use thiserror::Error;

/// The swarm's shared secret.
#[derive(Clone, PartialEq, Eq)]
pub struct SwarmKey([u8; 32]);

impl std::fmt::Debug for SwarmKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SwarmKey(..)")
    }
}

/// A key file that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("swarm key must be 64 hexadecimal digits (32 bytes)")]
pub struct BadKey;

impl SwarmKey {
    /// A key from 32 bytes (the launcher draws them from the operating system).
    pub fn from_bytes(b: [u8; 32]) -> Self {
        Self(b)
    }
    /// Parses the key file's text: 64 hex digits, surrounding whitespace ignored.
    pub fn from_hex(text: &str) -> Result<Self, BadKey> {
        let t = text.trim();
        if t.len() != 64 {
            return Err(BadKey);
        }
        let mut b = [0u8; 32];
        for (i, byte) in b.iter_mut().enumerate() {
            *byte = u8::from_str_radix(t.get(2 * i..2 * i + 2).ok_or(BadKey)?, 16)
                .map_err(|_| BadKey)?;
        }
        Ok(Self(b))
    }
    /// The key file's text.
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// A command as the operator publishes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignedCommand {
    /// Unique id (random), for replay detection.
    pub id: [u8; 16],
    /// Issue time, seconds of the swarm clock.
    pub issued_at: f64,
    /// The plan version this command creates.
    pub plan_version: u64,
    /// The command.
    pub command: Command,
    /// HMAC-SHA256 over the fields above.
    pub mac: [u8; 32],
}

fn mac_of(
    key: &SwarmKey,
    id: &[u8; 16],
    issued_at: f64,
    plan_version: u64,
    command: &Command,
) -> [u8; 32] {
    let mut m = <Hmac<Sha256> as Mac>::new_from_slice(&key.0).expect("HMAC takes any key length");
    m.update(&encode(&(id, issued_at.to_bits(), plan_version, command)));
    m.finalize().into_bytes().into()
}

impl SignedCommand {
    /// Signs `command` as plan `plan_version`, issued at `issued_at` with id `id`.
    pub fn sign(
        key: &SwarmKey,
        id: [u8; 16],
        issued_at: f64,
        plan_version: u64,
        command: Command,
    ) -> Self {
        let mac = mac_of(key, &id, issued_at, plan_version, &command);
        Self {
            id,
            issued_at,
            plan_version,
            command,
            mac,
        }
    }
}

/// Why a command was rejected.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Rejected {
    /// The MAC does not match: unsigned, wrong key, or altered.
    #[error("bad signature")]
    BadSignature,
    /// Issued too long ago.
    #[error("stale: issued {age:.1} s ago, more than {max:.1} s")]
    Stale {
        /// Its age.
        age: f64,
        /// The limit.
        max: f64,
    },
    /// Issued in the future beyond the clock tolerance.
    #[error("issued {0:.1} s in the future")]
    Future(f64),
    /// Seen before.
    #[error("replayed command")]
    Replayed,
}

/// Checks commands and remembers the ids it accepted while they could still be replayed.
#[derive(Debug, Clone)]
pub struct Verifier {
    /// The swarm key.
    key: SwarmKey,
    /// Oldest acceptable issue time relative to now, seconds.
    max_age_s: f64,
    /// Clock skew tolerated into the future, seconds.
    max_skew_s: f64,
    /// Accepted ids with their issue time, forgotten once too old to be accepted anyway.
    seen: BTreeMap<[u8; 16], f64>,
}

impl Verifier {
    /// A verifier accepting commands at most `max_age_s` old and `max_skew_s` early.
    pub fn new(key: SwarmKey, max_age_s: f64, max_skew_s: f64) -> Self {
        Self {
            key,
            max_age_s,
            max_skew_s,
            seen: BTreeMap::new(),
        }
    }

    /// Accepts `c` at time `now`, or says why not. An accepted command is remembered so that
    /// the same bytes are refused next time.
    pub fn verify(&mut self, c: &SignedCommand, now: f64) -> Result<(), Rejected> {
        let want = mac_of(&self.key, &c.id, c.issued_at, c.plan_version, &c.command);
        // Constant-time comparison.
        let diff = want
            .iter()
            .zip(&c.mac)
            .fold(0u8, |acc, (a, b)| acc | (a ^ b));
        if diff != 0 || !c.issued_at.is_finite() {
            return Err(Rejected::BadSignature);
        }
        let age = now - c.issued_at;
        if age > self.max_age_s {
            return Err(Rejected::Stale {
                age,
                max: self.max_age_s,
            });
        }
        if -age > self.max_skew_s {
            return Err(Rejected::Future(-age));
        }
        let horizon = now - self.max_age_s;
        self.seen.retain(|_, t| *t >= horizon);
        if self.seen.contains_key(&c.id) {
            return Err(Rejected::Replayed);
        }
        self.seen.insert(c.id, c.issued_at);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(b: u8) -> SwarmKey {
        SwarmKey::from_bytes([b; 32])
    }

    #[test]
    fn hmac_matches_the_rfc_4231_vector() {
        // RFC 4231 test case 2, computed by the hmac crate the same way `mac_of` does.
        let mut m = <Hmac<Sha256> as Mac>::new_from_slice(b"Jefe").unwrap();
        m.update(b"what do ya want for nothing?");
        let out: [u8; 32] = m.finalize().into_bytes().into();
        let hex: String = out.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(
            hex,
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
        );
    }

    #[test]
    fn good_commands_pass_once() {
        let mut v = Verifier::new(key(1), 60.0, 5.0);
        let c = SignedCommand::sign(&key(1), [7; 16], 100.0, 3, Command::Pause);
        assert_eq!(v.verify(&c, 101.0), Ok(()));
        assert_eq!(v.verify(&c, 102.0), Err(Rejected::Replayed));
        let d = SignedCommand::sign(&key(1), [8; 16], 101.0, 4, Command::Resume);
        assert_eq!(v.verify(&d, 102.0), Ok(()));
    }

    #[test]
    fn bad_commands_are_rejected_with_a_reason() {
        let mut v = Verifier::new(key(1), 60.0, 5.0);
        let wrong_key = SignedCommand::sign(&key(2), [1; 16], 100.0, 1, Command::Recall);
        assert_eq!(v.verify(&wrong_key, 100.0), Err(Rejected::BadSignature));
        let mut altered = SignedCommand::sign(&key(1), [2; 16], 100.0, 1, Command::Pause);
        altered.command = Command::Recall;
        assert_eq!(v.verify(&altered, 100.0), Err(Rejected::BadSignature));
        let unsigned = SignedCommand {
            mac: [0; 32],
            ..SignedCommand::sign(&key(1), [3; 16], 100.0, 1, Command::Pause)
        };
        assert_eq!(v.verify(&unsigned, 100.0), Err(Rejected::BadSignature));
        let old = SignedCommand::sign(&key(1), [4; 16], 10.0, 1, Command::Pause);
        assert!(matches!(v.verify(&old, 100.0), Err(Rejected::Stale { .. })));
        let future = SignedCommand::sign(&key(1), [5; 16], 200.0, 1, Command::Pause);
        assert!(matches!(v.verify(&future, 100.0), Err(Rejected::Future(_))));
    }

    #[test]
    fn key_files_round_trip_and_refuse_garbage() {
        let k = SwarmKey::from_bytes(core::array::from_fn(|i| i as u8));
        assert_eq!(
            SwarmKey::from_hex(&format!("  {}\n", k.to_hex())).unwrap(),
            k
        );
        assert_eq!(SwarmKey::from_hex("abc"), Err(BadKey));
        assert_eq!(SwarmKey::from_hex(&"zz".repeat(32)), Err(BadKey));
        assert_eq!(format!("{k:?}"), "SwarmKey(..)");
    }
}
