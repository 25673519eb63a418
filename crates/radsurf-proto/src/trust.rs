//! Who may say what on the bus (DESIGN.md "The bus and its trust model").
//!
//! Every party holds an Ed25519 key pair ([`Identity`]). The operator signs the swarm's
//! [`Roster`] (robot id -> public key, and the operator's own public key), which every robot
//! is given at enrolment. Then:
//!
//! - a record carries its origin's signature ([`SignedRecord`]), so that it stays verifiable
//!   however many robots relay it;
//! - every message a robot sends is sealed by it ([`Sealed`]): sender, send time and a
//!   per-process counter under its signature, so that a copy sent again is a replay;
//! - a plan exists only as the operator's signed plan ([`SignedPlan`]); robots pass the
//!   operator's bytes on and never mint plans. A plan's version is its issue time in
//!   milliseconds of the swarm clock, and a robot refuses versions from the future beyond the
//!   clock skew it tolerates: no one, the operator included, can push the version to the end
//!   of its range.
//!
//! [`Gate`] checks all of it, sans-IO: the brain and the operator's tools call it with the
//! time; it keeps a bounded replay window per roster member, which the daemon persists.
//! Every signature covers a domain tag and the swarm's name, so that a signature made for
//! one kind of message or one swarm is not valid for another.

use crate::{encode, Command, Message, Plan, WireRecord};
use ed25519_dalek::{Signer, SigningKey, VerifyingKey};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::{Arc, Mutex};
use thiserror::Error;

/// An Ed25519 signature.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Sig(pub [u8; 64]);

impl std::fmt::Debug for Sig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Sig({}..)", hex(&self.0[..4]))
    }
}

impl Serialize for Sig {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        let mut t = s.serialize_tuple(64)?;
        for b in &self.0 {
            t.serialize_element(b)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Sig {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Sig;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("64 signature bytes")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut a: A) -> Result<Sig, A::Error> {
                let mut out = [0u8; 64];
                for (i, b) in out.iter_mut().enumerate() {
                    *b = a
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(Sig(out))
            }
        }
        d.deserialize_tuple(64, V)
    }
}

/// An Ed25519 public key (32 bytes, as RFC 8032 writes it).
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct PublicKey(pub [u8; 32]);

impl std::fmt::Debug for PublicKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PublicKey({})", hex(&self.0))
    }
}

impl PublicKey {
    /// Lower-case hex, 64 digits.
    pub fn to_hex(&self) -> String {
        hex(&self.0)
    }
    /// Parses 64 hex digits.
    pub fn from_hex(text: &str) -> Result<Self, TrustError> {
        Ok(Self(unhex32(text)?))
    }
}

/// A key pair that signs. Its `Debug` shows the public half only.
#[derive(Clone)]
pub struct Identity {
    /// The secret key.
    key: SigningKey,
    /// Where this process's other gates learn that a signature made here is good (see
    /// [`Identity::vouch_into`]); `None` in a daemon, which is the only gate of its process.
    vouch: Option<VerifyMemo>,
}

impl std::fmt::Debug for Identity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Identity({})", self.public().to_hex())
    }
}

impl Identity {
    /// The key pair of a 32-byte secret seed (the launcher draws it from the operating
    /// system; the lockstep simulator derives it from the scenario's seed).
    pub fn from_seed(seed: [u8; 32]) -> Self {
        Self {
            key: SigningKey::from_bytes(&seed),
            vouch: None,
        }
    }
    /// Records every signature made from now on in `memo` as verified: a signature this
    /// process made with this key over these exact bytes is good, so the gates sharing the
    /// memo (the lockstep simulator's robots) need not verify it again.
    pub fn vouch_into(&mut self, memo: VerifyMemo) {
        self.vouch = Some(memo);
    }
    /// The public half.
    pub fn public(&self) -> PublicKey {
        PublicKey(self.key.verifying_key().to_bytes())
    }
    /// The secret key file's text: 64 hex digits of the seed.
    pub fn to_hex(&self) -> String {
        hex(&self.key.to_bytes())
    }
    /// Parses a secret key file: 64 hex digits, surrounding whitespace ignored.
    pub fn from_hex(text: &str) -> Result<Self, TrustError> {
        Ok(Self::from_seed(unhex32(text)?))
    }
    fn sign(&self, bytes: &[u8]) -> Sig {
        let sig = Sig(self.key.sign(bytes).to_bytes());
        if let Some(m) = &self.vouch {
            m.insert(&self.key.verifying_key(), bytes, &sig);
        }
        sig
    }
}

/// Why a key, roster or message is not accepted.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrustError {
    /// A key's text is not 64 hex digits.
    #[error("a key must be 64 hexadecimal digits (32 bytes)")]
    BadKeyText,
    /// A public key that is not a valid Ed25519 point.
    #[error("not a valid Ed25519 public key: {0}")]
    BadPublicKey(String),
    /// The roster file cannot be read.
    #[error("roster: {0}")]
    RosterSyntax(String),
    /// The roster's content is not usable.
    #[error("roster: {0}")]
    RosterInvalid(String),
    /// The roster's signature does not verify under its operator key.
    #[error("roster: the signature does not verify under the operator key it names")]
    RosterSignature,
}

/// Why a message was refused. Every refusal is counted by its [`Refused::kind`].
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Refused {
    /// The sender is not in the roster.
    #[error("sender {0} is not in the roster")]
    UnknownSender(u32),
    /// The seal's signature does not verify under the sender's roster key.
    #[error("bad signature on a message from {0}")]
    BadSignature(u32),
    /// The key expression names one robot and the seal another.
    #[error("published on robot {key}'s key but sealed by {sender}")]
    WrongKey {
        /// Robot of the key expression.
        key: u32,
        /// Sender of the seal.
        sender: u32,
    },
    /// The message claims to be from someone other than its sender.
    #[error("robot {sender} sent a message in the name of {claimed}")]
    Impersonation {
        /// Who sealed it.
        sender: u32,
        /// Who the content says it is from.
        claimed: u32,
    },
    /// Already accepted once, or older than the sender's replay window.
    #[error("replayed message from {0}")]
    Replayed(u32),
    /// Sent too long ago.
    #[error("stale: sent {age_s:.1} s ago, more than {max_s:.1} s")]
    Stale {
        /// Its age, seconds of the swarm clock.
        age_s: f64,
        /// The limit.
        max_s: f64,
    },
    /// Sent in the future beyond the clock skew tolerated.
    #[error(
        "from {ahead_s:.1} s in the future (more than the {max_s:.1} s of clock skew tolerated)"
    )]
    Future {
        /// How far ahead.
        ahead_s: f64,
        /// The tolerance.
        max_s: f64,
    },
    /// A record whose origin is not in the roster.
    #[error("record of origin {0}, which is not in the roster")]
    UnknownOrigin(u32),
    /// A record whose signature does not verify under its origin's key.
    #[error("record ({origin}, {seq}) does not carry its origin's signature")]
    BadRecord {
        /// Claimed origin.
        origin: u32,
        /// Sequence number.
        seq: u64,
    },
    /// A plan not signed by the operator.
    #[error("plan version {0} is not signed by the operator")]
    BadPlan(u64),
    /// A kind of message that is never sent on this key.
    #[error("unexpected {0} message")]
    Unexpected(&'static str),
    /// A payload that does not decode.
    #[error("undecodable message: {0}")]
    Undecodable(String),
    /// An origin signed two different records under one sequence number (one is kept by
    /// the map's fixed rule; the origin is flagged).
    #[error("robot {origin} equivocates: two different records signed as ({origin}, {seq})")]
    Equivocation {
        /// The origin.
        origin: u32,
        /// The sequence number.
        seq: u64,
    },
}

impl Refused {
    /// A short stable name of the refusal's kind, for counters and rate-limited logs.
    pub fn kind(&self) -> &'static str {
        match self {
            Refused::UnknownSender(_) => "unknown_sender",
            Refused::BadSignature(_) => "bad_signature",
            Refused::WrongKey { .. } => "wrong_key",
            Refused::Impersonation { .. } => "impersonation",
            Refused::Replayed(_) => "replayed",
            Refused::Stale { .. } => "stale",
            Refused::Future { .. } => "future",
            Refused::UnknownOrigin(_) => "unknown_origin",
            Refused::BadRecord { .. } => "bad_record",
            Refused::BadPlan(_) => "bad_plan",
            Refused::Unexpected(_) => "unexpected",
            Refused::Undecodable(_) => "undecodable",
            Refused::Equivocation { .. } => "equivocation",
        }
    }
}

/// The swarm's membership, signed by the operator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Roster {
    /// The swarm's name (signatures cover it).
    pub swarm: String,
    /// The operator's public key: the only key that signs plans and rosters.
    pub operator: PublicKey,
    /// Robot id -> its public key, by increasing id.
    pub robots: Vec<(u32, PublicKey)>,
}

/// A roster with the operator's signature, as handed to each robot.
#[derive(Debug, Clone, PartialEq)]
pub struct SignedRoster {
    /// The content.
    pub roster: Roster,
    /// The operator's signature over it.
    pub sig: Sig,
}

/// The roster file's layout (TOML, hex keys, for people and `radsurf keys` alike).
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RosterFile {
    swarm: String,
    operator: String,
    signature: String,
    #[serde(default)]
    robots: Vec<RobotEntry>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotEntry {
    id: u32,
    key: String,
}

const ROSTER_DOMAIN: &[u8] = b"radsurf/roster/v1";
const RECORD_DOMAIN: &[u8] = b"radsurf/record/v1";
const SEAL_DOMAIN: &[u8] = b"radsurf/sealed/v1";
const PLAN_DOMAIN: &[u8] = b"radsurf/plan/v1";

fn signed_bytes<T: Serialize>(domain: &[u8], swarm: &str, value: &T) -> Vec<u8> {
    let mut out = domain.to_vec();
    out.extend(encode(&(swarm, value)));
    out
}

impl Roster {
    /// Checks the content: a valid swarm name, robot ids > 0 and unique, sorted, every key
    /// a valid point, no robot holding the operator's key.
    fn check(&self) -> Result<(), TrustError> {
        crate::keys::Keys::new(&self.swarm)
            .map_err(|e| TrustError::RosterInvalid(e.to_string()))?;
        let mut seen = BTreeSet::new();
        for (id, k) in &self.robots {
            if *id == 0 {
                return Err(TrustError::RosterInvalid("robot id 0 is reserved".into()));
            }
            if !seen.insert(*id) {
                return Err(TrustError::RosterInvalid(format!(
                    "robot {id} listed twice"
                )));
            }
            if *k == self.operator {
                return Err(TrustError::RosterInvalid(format!(
                    "robot {id} holds the operator's key"
                )));
            }
            verifying(k)?;
        }
        verifying(&self.operator)?;
        Ok(())
    }

    /// Signs the roster as the operator (whose public key must be the roster's).
    pub fn sign(mut self, operator: &Identity) -> Result<SignedRoster, TrustError> {
        self.robots.sort_by_key(|(id, _)| *id);
        if operator.public() != self.operator {
            return Err(TrustError::RosterInvalid(
                "signed by a key other than the operator key it names".into(),
            ));
        }
        self.check()?;
        let sig = operator.sign(&signed_bytes(ROSTER_DOMAIN, &self.swarm, &self));
        Ok(SignedRoster { roster: self, sig })
    }
}

impl SignedRoster {
    /// Checks the content and the operator's signature.
    pub fn verify(&self) -> Result<(), TrustError> {
        self.roster.check()?;
        let r = &self.roster;
        if verify(
            &r.operator,
            &signed_bytes(ROSTER_DOMAIN, &r.swarm, r),
            &self.sig,
        ) {
            Ok(())
        } else {
            Err(TrustError::RosterSignature)
        }
    }

    /// The roster file's text.
    pub fn to_toml(&self) -> String {
        let f = RosterFile {
            swarm: self.roster.swarm.clone(),
            operator: self.roster.operator.to_hex(),
            signature: hex(&self.sig.0),
            robots: self
                .roster
                .robots
                .iter()
                .map(|(id, k)| RobotEntry {
                    id: *id,
                    key: k.to_hex(),
                })
                .collect(),
        };
        toml::to_string(&f).expect("a roster is plain data")
    }

    /// Parses and verifies a roster file.
    pub fn from_toml(text: &str) -> Result<Self, TrustError> {
        let f: RosterFile =
            toml::from_str(text).map_err(|e| TrustError::RosterSyntax(e.message().to_string()))?;
        let sig = unhex(&f.signature, 64)
            .map_err(|_| TrustError::RosterSyntax("signature must be 128 hex digits".into()))?;
        let mut robots = Vec::new();
        for e in &f.robots {
            let k = PublicKey::from_hex(&e.key).map_err(|_| {
                TrustError::RosterSyntax(format!("robot {}: key must be 64 hex digits", e.id))
            })?;
            robots.push((e.id, k));
        }
        let s = SignedRoster {
            roster: Roster {
                swarm: f.swarm,
                operator: PublicKey::from_hex(&f.operator).map_err(|_| {
                    TrustError::RosterSyntax("operator: key must be 64 hex digits".into())
                })?,
                robots,
            },
            sig: Sig(sig.try_into().expect("64 bytes")),
        };
        if !s.roster.robots.windows(2).all(|w| w[0].0 < w[1].0) {
            return Err(TrustError::RosterInvalid(
                "robots must be listed by increasing id, each once".into(),
            ));
        }
        s.verify()?;
        Ok(s)
    }
}

/// A record with its origin's signature.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SignedRecord {
    /// The record.
    pub record: WireRecord,
    /// Its origin's signature over it.
    pub sig: Sig,
}

impl SignedRecord {
    /// Signs a record of swarm `swarm` as its origin.
    pub fn sign(record: WireRecord, swarm: &str, origin: &Identity) -> Self {
        let sig = origin.sign(&signed_bytes(RECORD_DOMAIN, swarm, &record));
        Self { record, sig }
    }
}

/// A message under its sender's signature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sealed {
    /// Who sent it (a roster robot id).
    pub sender: u32,
    /// When, seconds of the swarm clock.
    pub sent_at: f64,
    /// The sender's message counter (with `sent_at`, orders its messages: see [`Gate`]).
    pub counter: u64,
    /// The content.
    pub message: Message,
    /// The sender's signature over all of the above.
    pub sig: Sig,
}

impl Sealed {
    /// Seals `message` as `sender`.
    pub fn seal(
        message: Message,
        sender: u32,
        sent_at: f64,
        counter: u64,
        swarm: &str,
        who: &Identity,
    ) -> Self {
        let sig = who.sign(&signed_bytes(
            SEAL_DOMAIN,
            swarm,
            &(sender, sent_at.to_bits(), counter, &message),
        ));
        Self {
            sender,
            sent_at,
            counter,
            message,
            sig,
        }
    }
}

/// An operator's plan: the whole plan, so that a robot that missed earlier commands still
/// has everything, with the command that made it (for the logs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignedPlan {
    /// The plan; its version is its issue time, milliseconds of the swarm clock.
    pub plan: Plan,
    /// The command that made it from the plan before.
    pub command: Command,
    /// The operator's signature over both.
    pub sig: Sig,
}

impl SignedPlan {
    /// Signs `plan` as the operator.
    pub fn sign(plan: Plan, command: Command, swarm: &str, operator: &Identity) -> Self {
        let sig = operator.sign(&signed_bytes(PLAN_DOMAIN, swarm, &(&plan, &command)));
        Self { plan, command, sig }
    }
    /// Its issue time, seconds of the swarm clock.
    pub fn issued_at(&self) -> f64 {
        self.plan.version as f64 / 1000.0
    }
}

/// A plan version for a plan issued at `t` seconds of the swarm clock, after `previous`.
pub fn plan_version(t: f64, previous: u64) -> u64 {
    let ms = if t.is_finite() && t > 0.0 {
        (t * 1000.0).floor() as u64
    } else {
        0
    };
    ms.max(previous + 1)
}

/// How much the gate tolerates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Windows {
    /// Messages sent longer ago than this are stale, seconds of the swarm clock.
    pub max_age_s: f64,
    /// Messages and plans from further in the future than this are refused, seconds.
    pub max_skew_s: f64,
}

/// Messages remembered per sender for replay detection; an older one is refused.
pub const REPLAY_WINDOW: usize = 512;

/// What the gate remembers of one sender's messages: the newest [`REPLAY_WINDOW`] stamps
/// accepted, and the floor at or below which everything is refused.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Replay {
    /// Stamps `(sent_at bits, counter)` at or below this are refused.
    floor: (u64, u64),
    /// Stamps above the floor accepted so far.
    seen: BTreeSet<(u64, u64)>,
}

impl Replay {
    /// Accepts a stamp once; refuses one at or below the floor.
    fn admit(&mut self, stamp: (u64, u64)) -> bool {
        if stamp <= self.floor || !self.seen.insert(stamp) {
            return false;
        }
        while self.seen.len() > REPLAY_WINDOW {
            if let Some(first) = self.seen.pop_first() {
                self.floor = first;
            }
        }
        true
    }
}

/// Orders a finite non-negative time by its bits (IEEE 754 bits of non-negative doubles
/// sort as the numbers do).
fn time_bits(t: f64) -> u64 {
    t.max(0.0).to_bits()
}

/// Signatures verified once in a process that holds many gates (the lockstep simulator's
/// robots hear the same broadcasts): a signature's key and exact signed bytes, so that a hit
/// is the very same verification, never a weaker one. At most [`VerifyMemo::CAPACITY`]
/// entries (cleared when full). A daemon has one gate and no use for it.
#[derive(Debug, Clone, Default)]
pub struct VerifyMemo(Arc<Mutex<Verified>>);

/// Signature -> (public key, signed bytes) of each verification done.
type Verified = HashMap<[u8; 64], ([u8; 32], Vec<u8>)>;

impl VerifyMemo {
    /// Entries kept at most.
    pub const CAPACITY: usize = 1 << 16;

    fn hit(&self, key: &VerifyingKey, bytes: &[u8], sig: &Sig) -> bool {
        let m = self.0.lock().expect("memo lock");
        m.get(&sig.0)
            .is_some_and(|(k, b)| k == key.as_bytes() && b.as_slice() == bytes)
    }

    fn insert(&self, key: &VerifyingKey, bytes: &[u8], sig: &Sig) {
        let mut m = self.0.lock().expect("memo lock");
        if m.len() >= Self::CAPACITY {
            m.clear();
        }
        m.insert(sig.0, (key.to_bytes(), bytes.to_vec()));
    }
}

/// The check every message passes before it changes anything (sans-IO).
#[derive(Debug, Clone)]
pub struct Gate {
    /// The roster it enforces.
    roster: SignedRoster,
    /// Decompressed keys of the roster's robots.
    robots: BTreeMap<u32, VerifyingKey>,
    /// The operator's key, decompressed.
    operator: VerifyingKey,
    /// Tolerances.
    windows: Windows,
    /// Per roster robot, its replay window (bounded by the roster's size times
    /// [`REPLAY_WINDOW`]).
    replay: BTreeMap<u32, Replay>,
    /// Refusals so far by kind.
    refused: BTreeMap<&'static str, u64>,
    /// Verifications shared with the other gates of this process, if any.
    memo: Option<VerifyMemo>,
    /// Signatures checked by this gate (memo hits not counted): what trust costs, for the
    /// daemon's telemetry.
    checks: std::cell::Cell<u64>,
}

fn verifying(k: &PublicKey) -> Result<VerifyingKey, TrustError> {
    VerifyingKey::from_bytes(&k.0).map_err(|e| TrustError::BadPublicKey(e.to_string()))
}

fn verify(k: &PublicKey, bytes: &[u8], sig: &Sig) -> bool {
    verifying(k).is_ok_and(|v| verify_with(&v, bytes, sig))
}

fn verify_with(v: &VerifyingKey, bytes: &[u8], sig: &Sig) -> bool {
    v.verify_strict(bytes, &ed25519_dalek::Signature::from_bytes(&sig.0))
        .is_ok()
}

impl Gate {
    /// A gate enforcing `roster` (verified again here).
    pub fn new(roster: SignedRoster, windows: Windows) -> Result<Self, TrustError> {
        roster.verify()?;
        let robots = roster
            .roster
            .robots
            .iter()
            .map(|(id, k)| Ok((*id, verifying(k)?)))
            .collect::<Result<_, TrustError>>()?;
        let operator = verifying(&roster.roster.operator)?;
        Ok(Self {
            roster,
            robots,
            operator,
            windows,
            replay: BTreeMap::new(),
            refused: BTreeMap::new(),
            memo: None,
            checks: std::cell::Cell::new(0),
        })
    }

    /// Shares verifications with the other gates of this process.
    pub fn share_memo(&mut self, memo: VerifyMemo) {
        self.memo = Some(memo);
    }

    /// Verifies `sig` over `bytes` under `key`, through the memo when there is one.
    fn verified(&self, key: &VerifyingKey, bytes: &[u8], sig: &Sig) -> bool {
        let check = || {
            self.checks.set(self.checks.get() + 1);
            verify_with(key, bytes, sig)
        };
        match &self.memo {
            Some(m) if m.hit(key, bytes, sig) => true,
            Some(m) => {
                let ok = check();
                if ok {
                    m.insert(key, bytes, sig);
                }
                ok
            }
            None => check(),
        }
    }

    /// Signatures this gate has checked (a memo's answers are not checks).
    pub fn signature_checks(&self) -> u64 {
        self.checks.get()
    }

    /// The roster it enforces.
    pub fn roster(&self) -> &SignedRoster {
        &self.roster
    }
    /// The swarm's name.
    pub fn swarm(&self) -> &str {
        &self.roster.roster.swarm
    }
    /// Whether `id` is a roster robot.
    pub fn is_member(&self, id: u32) -> bool {
        self.robots.contains_key(&id)
    }
    /// The tolerances.
    pub fn windows(&self) -> Windows {
        self.windows
    }

    /// Counts a refusal and hands it back.
    pub fn refuse(&mut self, r: Refused) -> Refused {
        *self.refused.entry(r.kind()).or_default() += 1;
        r
    }

    /// Refusals so far, by kind.
    pub fn refusals(&self) -> &BTreeMap<&'static str, u64> {
        &self.refused
    }

    /// Checks a sealed message at time `now`: a roster sender, its signature, fresh, not a
    /// replay. The message's content is checked by [`Gate::check_record`] and
    /// [`Gate::check_plan`] where it holds records or a plan.
    pub fn open(&mut self, s: &Sealed, now: f64) -> Result<(), Refused> {
        let r = self.open_inner(s, now);
        r.map_err(|e| self.refuse(e))
    }

    fn open_inner(&mut self, s: &Sealed, now: f64) -> Result<(), Refused> {
        let key = self
            .robots
            .get(&s.sender)
            .ok_or(Refused::UnknownSender(s.sender))?;
        let bytes = signed_bytes(
            SEAL_DOMAIN,
            &self.roster.roster.swarm,
            &(s.sender, s.sent_at.to_bits(), s.counter, &s.message),
        );
        if !self.verified(key, &bytes, &s.sig) {
            return Err(Refused::BadSignature(s.sender));
        }
        self.fresh(s.sent_at, now)?;
        let stamp = (time_bits(s.sent_at), s.counter);
        if !self.replay.entry(s.sender).or_default().admit(stamp) {
            return Err(Refused::Replayed(s.sender));
        }
        Ok(())
    }

    /// Refuses a time outside `[now - max_age, now + max_skew]`.
    fn fresh(&self, t: f64, now: f64) -> Result<(), Refused> {
        let w = self.windows;
        if !t.is_finite() || t - now > w.max_skew_s {
            return Err(Refused::Future {
                ahead_s: t - now,
                max_s: w.max_skew_s,
            });
        }
        if now - t > w.max_age_s {
            return Err(Refused::Stale {
                age_s: now - t,
                max_s: w.max_age_s,
            });
        }
        Ok(())
    }

    /// Checks a record's origin signature (not counted: the caller counts what it drops).
    pub fn check_record(&self, r: &SignedRecord) -> Result<(), Refused> {
        let o = r.record.origin;
        let key = self.robots.get(&o).ok_or(Refused::UnknownOrigin(o))?;
        let bytes = signed_bytes(RECORD_DOMAIN, &self.roster.roster.swarm, &r.record);
        if self.verified(key, &bytes, &r.sig) {
            Ok(())
        } else {
            Err(Refused::BadRecord {
                origin: o,
                seq: r.record.seq,
            })
        }
    }

    /// Checks a plan: the operator's signature, and a version (issue time) not beyond the
    /// clock skew tolerated; with `direct` (an operator command, not a relayed plan), also
    /// not stale.
    pub fn check_plan(&mut self, p: &SignedPlan, now: f64, direct: bool) -> Result<(), Refused> {
        let r = self.check_plan_inner(p, now, direct);
        r.map_err(|e| self.refuse(e))
    }

    fn check_plan_inner(&self, p: &SignedPlan, now: f64, direct: bool) -> Result<(), Refused> {
        let bytes = signed_bytes(
            PLAN_DOMAIN,
            &self.roster.roster.swarm,
            &(&p.plan, &p.command),
        );
        if !self.verified(&self.operator, &bytes, &p.sig) {
            return Err(Refused::BadPlan(p.plan.version));
        }
        let t = p.issued_at();
        match self.fresh(t, now) {
            Err(e @ Refused::Future { .. }) => Err(e),
            Err(e) if direct => Err(e),
            _ => Ok(()),
        }
    }

    /// The replay windows, to persist across a restart.
    pub fn replay_state(&self) -> &BTreeMap<u32, Replay> {
        &self.replay
    }

    /// Restores persisted replay windows (for roster robots only).
    pub fn restore_replay(&mut self, state: BTreeMap<u32, Replay>) {
        for (id, w) in state {
            if self.robots.contains_key(&id) && w.seen.len() <= REPLAY_WINDOW {
                self.replay.insert(id, w);
            }
        }
    }
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(text: &str, n: usize) -> Result<Vec<u8>, TrustError> {
    let t = text.trim();
    if t.len() != 2 * n || !t.is_ascii() {
        return Err(TrustError::BadKeyText);
    }
    (0..n)
        .map(|i| u8::from_str_radix(&t[2 * i..2 * i + 2], 16).map_err(|_| TrustError::BadKeyText))
        .collect()
}

fn unhex32(text: &str) -> Result<[u8; 32], TrustError> {
    Ok(unhex(text, 32)?.try_into().expect("32 bytes"))
}

#[cfg(test)]
mod tests;
