//! radsurf's wire messages: what robots and the operator exchange, as plain data, and their
//! encoding (serde + bincode 2 behind a leading format version and a size limit checked
//! before decoding). Every encode and decode call is in this file, so that moving to another
//! serde format is a one-file change.
#![deny(missing_docs)]

pub mod keys;
pub mod trust;

pub use trust::{Sealed, SignedPlan, SignedRecord};

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Format version written as the first byte of every payload.
pub const FORMAT_VERSION: u8 = 1;
/// Largest payload accepted, bytes (kept well under Zenoh's 64 KiB fragmentation point for
/// record batches; snapshots are chunked).
pub const MAX_PAYLOAD: usize = 60 * 1024;
/// Most records in one batch, so that a batch stays under [`MAX_PAYLOAD`].
pub const MAX_BATCH: usize = 300;

/// A measurement record on the wire (see `radsurf-map`'s `Record`; same fields).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WireRecord {
    /// Robot that measured.
    pub origin: u32,
    /// Its sequence number.
    pub seq: u64,
    /// Start time, simulated seconds.
    pub t0: f64,
    /// End time.
    pub t1: f64,
    /// Position at `t0`.
    pub p0: [f64; 2],
    /// Position at `t1`.
    pub p1: [f64; 2],
    /// Counts.
    pub counts: u64,
    /// Detector efficiency.
    pub chi: f64,
    /// Detector height.
    pub standoff_m: f64,
    /// Calibrated background.
    pub background_cps: f64,
}

/// What a robot is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Mode {
    /// Mapping.
    Surveying,
    /// Every cell of the region at target by its own map: heading to the rally point.
    Complete,
    /// Stopped by the operator.
    Paused,
    /// Sent to the rally point by the operator.
    Recalled,
    /// Persistent monitoring, its map complete: patrolling ground whose visit has aged, and
    /// re-surveying where a change was detected.
    Patrolling,
}

impl Mode {
    /// Lower-case name for people.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Surveying => "surveying",
            Mode::Complete => "complete",
            Mode::Paused => "paused",
            Mode::Recalled => "recalled",
            Mode::Patrolling => "patrolling",
        }
    }
}

/// The operator's plan: what the swarm is asked to do. A newer version replaces an older one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Monotonic version; 0 is the scenario's initial plan.
    pub version: u64,
    /// The region (convex polygon vertices).
    pub region: Vec<[f64; 2]>,
    /// A priority zone and its weight (cells outside it keep weight 1).
    pub focus: Option<(Vec<[f64; 2]>, f64)>,
    /// Target entropy, bits.
    pub target_bits: f64,
    /// Stopped by the operator.
    pub paused: bool,
    /// Sent to the rally point.
    pub recalled: bool,
    /// Persistent monitoring: once complete, keep patrolling and re-survey where a change
    /// is detected.
    pub persistent: bool,
}

impl Plan {
    /// The plan this command makes of this one (same version: the operator sets the new
    /// plan's version when signing it). Validation is the robot's and the operator tool's.
    pub fn apply(&self, command: &Command) -> Plan {
        let mut p = self.clone();
        match command {
            Command::SetRegion(v) => p.region = v.clone(),
            Command::SetFocus { polygon, weight } => p.focus = Some((polygon.clone(), *weight)),
            Command::ClearFocus => p.focus = None,
            Command::SetTarget(t) => p.target_bits = *t,
            Command::Pause => p.paused = true,
            Command::Resume => p.paused = false,
            Command::Recall => p.recalled = true,
            Command::Release => p.recalled = false,
            Command::SetPersistent(on) => p.persistent = *on,
        }
        p
    }
}

/// An operator command, as plain data (the operator signs the plan it makes: see
/// [`trust::SignedPlan`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Command {
    /// Map this region instead.
    SetRegion(Vec<[f64; 2]>),
    /// Weight the information inside this polygon.
    SetFocus {
        /// Convex polygon.
        polygon: Vec<[f64; 2]>,
        /// Weight inside it (outside stays 1).
        weight: f64,
    },
    /// Remove the focus zone.
    ClearFocus,
    /// A new target entropy.
    SetTarget(f64),
    /// Stop where you are.
    Pause,
    /// Carry on after a pause.
    Resume,
    /// Go to the rally point and stay.
    Recall,
    /// Carry on after a recall.
    Release,
    /// Enter (`true`) or leave persistent monitoring.
    SetPersistent(bool),
}

/// A change the robot's map detected (its tracker's alarm), as the state reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChangeSeen {
    /// When the alarm was raised (the newest record's end then), simulated seconds.
    pub raised_s: f64,
    /// The change happened before the end of the epoch starting here, simulated seconds.
    pub since_s: f64,
    /// Where its forgetting is centred, metres.
    pub at: [f64; 2],
    /// More counts than before (something appeared or came near); else fewer.
    pub rise: bool,
}

/// A robot's periodic state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// Robot id.
    pub id: u32,
    /// Time it was sent, simulated seconds.
    pub t: f64,
    /// Position.
    pub position: [f64; 2],
    /// Mode.
    pub mode: Mode,
    /// Version of the plan it follows.
    pub plan_version: u64,
    /// Its map digest.
    pub digest: [u8; 32],
    /// Its version vector: per origin, the contiguous prefix of sequence numbers held.
    pub versions: Vec<(u32, u64)>,
    /// Records held.
    pub records: u64,
    /// Fraction of the region at target by its map.
    pub fraction_at_target: f64,
    /// Stagnation escapes so far.
    pub escapes: u64,
    /// Messages and records it refused so far (forged, replayed, unknown, invalid).
    pub refused: u64,
    /// Origins it caught signing two different records under one sequence number.
    pub equivocators: Vec<u32>,
    /// The last operator plan it refused, with why (so that the operator's tool can say).
    pub refused_plan: Option<(u64, String)>,
    /// Change alarms its map raised so far.
    pub alarms: u64,
    /// The latest of them (at most [`CHANGES_IN_STATE`]), oldest first.
    pub changes: Vec<ChangeSeen>,
}

/// How many of its latest change alarms a state carries.
pub const CHANGES_IN_STATE: usize = 4;

/// A daemon's telemetry, the answer of its stats queryable (`Keys::stats_query`): what
/// crosses processes goes over the bus as data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DaemonStats {
    /// Robot id.
    pub id: u32,
    /// Records its map holds.
    pub records: u64,
    /// Records from peers refused as invalid.
    pub refused: u64,
    /// Records new to its map that arrived from peers.
    pub peer_records: u64,
    /// Median wall milliseconds from a peer's record's creation to its merge here.
    pub latency_p50_ms: Option<f64>,
    /// 99th percentile of the same.
    pub latency_p99_ms: Option<f64>,
    /// Refusals by kind (`radsurf-proto`'s `trust::Refused::kind`, and the daemon's own).
    pub refusals: Vec<(String, u64)>,
}

/// A request for records `[from, to)` of `origin`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Range {
    /// Origin robot.
    pub origin: u32,
    /// First sequence number wanted.
    pub from: u64,
    /// One past the last.
    pub to: u64,
}

/// Everything robots say to each other.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// Periodic state.
    State(State),
    /// A batch of records, each under its origin's signature (new ones, or an answer to a
    /// request).
    Records(Vec<SignedRecord>),
    /// "Send me these records, of any origin, if you hold them."
    Request {
        /// Who asks.
        from: u32,
        /// Whom it asks.
        to: u32,
        /// What it lacks.
        ranges: Vec<Range>,
    },
    /// The operator's signed plan, passed on robot to robot.
    Plan(SignedPlan),
    /// A daemon's telemetry (the answer of its stats queryable).
    Stats(DaemonStats),
    /// A robot's tick in one message: its state with the records it made since the last
    /// (at most [`UPDATE_RECORDS`]), under one seal instead of two.
    Update {
        /// The state, as [`Message::State`].
        state: State,
        /// The sender's new records, each under its signature, as [`Message::Records`].
        records: Vec<SignedRecord>,
    },
}

/// Records an [`Message::Update`] carries at most (more go as [`Message::Records`]
/// batches), so that an update with its state fits [`MAX_PAYLOAD`] as a batch does.
pub const UPDATE_RECORDS: usize = MAX_BATCH / 2;

impl Message {
    /// The state it carries (a `State` or an `Update`).
    pub fn state(&self) -> Option<&State> {
        match self {
            Message::State(s) | Message::Update { state: s, .. } => Some(s),
            _ => None,
        }
    }
    /// The records it carries (a `Records` batch or an `Update`; none otherwise).
    pub fn records(&self) -> &[SignedRecord] {
        match self {
            Message::Records(rs) | Message::Update { records: rs, .. } => rs,
            _ => &[],
        }
    }
}

/// Why a payload was refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// Empty payload.
    #[error("empty payload")]
    Empty,
    /// Larger than [`MAX_PAYLOAD`].
    #[error("payload of {0} bytes exceeds the limit of {MAX_PAYLOAD}")]
    TooLarge(usize),
    /// A format version this build does not speak.
    #[error("format version {0} (this build speaks {FORMAT_VERSION})")]
    Version(u8),
    /// Not a valid encoding of the expected type.
    #[error("malformed payload: {0}")]
    Malformed(String),
    /// Bytes left over after the value.
    #[error("{0} trailing bytes after the message")]
    Trailing(usize),
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<{ MAX_PAYLOAD }>()
}

/// Encodes a value behind the format version.
pub fn encode<T: Serialize>(value: &T) -> Vec<u8> {
    let mut out = vec![FORMAT_VERSION];
    out.extend(
        bincode::serde::encode_to_vec(value, config()).expect("in-memory encoding of plain data"),
    );
    out
}

/// Decodes a value written by [`encode`], refusing oversized, foreign-version, malformed or
/// over-long payloads.
pub fn decode<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, DecodeError> {
    let (&version, body) = bytes.split_first().ok_or(DecodeError::Empty)?;
    if bytes.len() > MAX_PAYLOAD {
        return Err(DecodeError::TooLarge(bytes.len()));
    }
    if version != FORMAT_VERSION {
        return Err(DecodeError::Version(version));
    }
    let (value, used): (T, usize) = bincode::serde::decode_from_slice(body, config())
        .map_err(|e| DecodeError::Malformed(e.to_string()))?;
    if used != body.len() {
        return Err(DecodeError::Trailing(body.len() - used));
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn signed(r: WireRecord) -> SignedRecord {
        SignedRecord {
            record: r,
            sig: trust::Sig([7; 64]),
        }
    }

    fn record() -> WireRecord {
        WireRecord {
            origin: 3,
            seq: 17,
            t0: 1.0,
            t1: 2.0,
            p0: [0.5, 1.5],
            p1: [1.5, 1.5],
            counts: 12,
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        }
    }

    #[test]
    fn golden_bytes_do_not_drift() {
        let bytes = encode(&Message::Request {
            from: 2,
            to: 5,
            ranges: vec![Range {
                origin: 1,
                from: 3,
                to: 300,
            }],
        });
        // Per bincode 2's specification of its standard configuration: version 1, variant 2
        // (Request), from 2, to 5, a one-element vector: origin 1, from 3, and to 300 as a
        // varint (values of 251 and above: the marker 251, then a little-endian u16).
        assert_eq!(bytes, vec![1, 2, 2, 5, 1, 1, 3, 251, 44, 1]);
        let bytes = encode(&Message::Records(vec![signed(record())]));
        assert_eq!(bytes.len(), 1 + 1 + 1 + 1 + 1 + 8 * 6 + 1 + 8 * 3 + 64);
        assert_eq!(&bytes[..5], &[1, 1, 1, 3, 17]);
    }

    #[test]
    fn persistent_monitoring_golden_bytes() {
        // Version 1; Command's ninth variant (8), then the bool as one byte.
        assert_eq!(encode(&Command::SetPersistent(true)), vec![1, 8, 1]);
        assert_eq!(encode(&Command::SetPersistent(false)), vec![1, 8, 0]);
        // A plan ends with its new flag: after `recalled`, one byte.
        let p = Plan {
            version: 1,
            region: vec![],
            focus: None,
            target_bits: 3.0,
            paused: false,
            recalled: false,
            persistent: true,
        };
        let mut want = vec![1, 1, 0, 0];
        want.extend_from_slice(&3.0f64.to_le_bytes());
        want.extend_from_slice(&[0, 0, 1]);
        assert_eq!(encode(&p), want);
        assert!(
            Plan {
                persistent: false,
                ..p.clone()
            }
            .apply(&Command::SetPersistent(true))
            .persistent
        );
        assert!(!p.apply(&Command::SetPersistent(false)).persistent);
    }

    #[test]
    fn daemon_stats_golden_bytes() {
        let bytes = encode(&DaemonStats {
            id: 4,
            records: 300,
            refused: 0,
            peer_records: 2,
            latency_p50_ms: Some(1.5),
            latency_p99_ms: None,
            refusals: vec![("replayed".into(), 3)],
        });
        // Version 1; id 4; records 300 as a varint (251, then little-endian u16 300 = 44, 1);
        // refused 0; peer_records 2; Some (1) then the f64 1.5 little-endian; None (0); one
        // refusal kind: the string's length 8, its bytes, the count 3.
        let mut want = vec![1, 4, 251, 44, 1, 0, 2, 1];
        want.extend_from_slice(&1.5f64.to_le_bytes());
        want.extend_from_slice(&[0, 1, 8]);
        want.extend_from_slice(b"replayed");
        want.push(3);
        assert_eq!(bytes, want);
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        assert_eq!(decode::<Message>(&[]), Err(DecodeError::Empty));
        assert_eq!(decode::<Message>(&[9, 0]), Err(DecodeError::Version(9)));
        assert!(matches!(
            decode::<Message>(&[1, 77]),
            Err(DecodeError::Malformed(_))
        ));
        let mut ok = encode(&Message::Records(vec![signed(record())]));
        ok.push(0);
        assert_eq!(decode::<Message>(&ok), Err(DecodeError::Trailing(1)));
        let ok = encode(&Message::Records(vec![signed(record())]));
        assert!(matches!(
            decode::<Message>(&ok[..ok.len() - 3]),
            Err(DecodeError::Malformed(_))
        ));
        assert!(matches!(
            decode::<Message>(&vec![1u8; MAX_PAYLOAD + 1]),
            Err(DecodeError::TooLarge(_))
        ));
        // A length prefix claiming a huge vector is refused by the limit, not allocated.
        assert!(decode::<Message>(&[1, 1, 252, 255, 255, 255, 255]).is_err());
    }

    #[test]
    fn a_full_batch_fits() {
        let batch = Message::Records(vec![
            signed(WireRecord {
                seq: u64::MAX,
                counts: u64::MAX,
                origin: u32::MAX,
                ..record()
            });
            MAX_BATCH
        ]);
        assert!(encode(&batch).len() <= MAX_PAYLOAD);
        // An update: a state naming 1000 origins, and its most records.
        let state = State {
            id: u32::MAX,
            t: 1.0,
            position: [1.0, 1.0],
            mode: Mode::Surveying,
            plan_version: u64::MAX,
            digest: [0; 32],
            versions: (0..1000).map(|o| (o, u64::MAX)).collect(),
            records: u64::MAX,
            fraction_at_target: 1.0,
            escapes: u64::MAX,
            refused: u64::MAX,
            equivocators: (0..1000).collect(),
            refused_plan: Some((u64::MAX, "x".repeat(200))),
            alarms: u64::MAX,
            changes: vec![
                ChangeSeen {
                    raised_s: 1.0,
                    since_s: 1.0,
                    at: [1.0, 1.0],
                    rise: true,
                };
                CHANGES_IN_STATE
            ],
        };
        let Message::Records(rs) = batch else {
            unreachable!()
        };
        let update = Message::Update {
            state,
            records: rs[..UPDATE_RECORDS].to_vec(),
        };
        assert!(encode(&update).len() <= MAX_PAYLOAD);
        assert_eq!(update.records().len(), UPDATE_RECORDS);
        assert_eq!(update.state().map(|s| s.id), Some(u32::MAX));
    }

    proptest! {
        #[test]
        fn round_trip(origin in any::<u32>(), seq in any::<u64>(), k in any::<u64>(), x in -1e6f64..1e6, mode in 0u8..5, v in any::<u64>(), rise in any::<bool>()) {
            let r = WireRecord { origin, seq, counts: k, p0: [x, -x], ..record() };
            let m = Message::Records(vec![signed(r), signed(r)]);
            prop_assert_eq!(decode::<Message>(&encode(&m)).unwrap(), m);
            let mode = [Mode::Surveying, Mode::Complete, Mode::Paused, Mode::Recalled, Mode::Patrolling][mode as usize % 5];
            let s = Message::State(State { id: origin, t: x, position: [x, x], mode, plan_version: v, digest: [7; 32], versions: vec![(origin, seq)], records: k, fraction_at_target: 0.5, escapes: v, refused: k, equivocators: vec![origin], refused_plan: Some((v, "stale".into())), alarms: k, changes: vec![ChangeSeen { raised_s: x, since_s: -x, at: [x, 1.0], rise }] });
            prop_assert_eq!(decode::<Message>(&encode(&s)).unwrap(), s.clone());
            let Message::State(state) = s else { unreachable!() };
            let u = Message::Update { state, records: vec![signed(r)] };
            prop_assert_eq!(decode::<Message>(&encode(&u)).unwrap(), u);
        }

        #[test]
        fn daemon_stats_round_trip(id in any::<u32>(), records in any::<u64>(), refused in any::<u64>(), peer in any::<u64>(), p50 in proptest::option::of(0.0f64..1e6), p99 in proptest::option::of(0.0f64..1e6)) {
            let s = DaemonStats { id, records, refused, peer_records: peer, latency_p50_ms: p50, latency_p99_ms: p99, refusals: vec![("stale".into(), refused)] };
            prop_assert_eq!(decode::<DaemonStats>(&encode(&s)).unwrap(), s);
        }

        #[test]
        fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
            let _ = decode::<Message>(&bytes);
            let mut b = bytes.clone();
            if !b.is_empty() { b[0] = FORMAT_VERSION; }
            let _ = decode::<Message>(&b);
        }
    }
}
