//! Every decoder of the wire: whatever the bytes, decoding returns a value or an error, never
//! panics; a value decoded re-encodes to bytes that decode to the same value (bincode's
//! varints accept non-minimal forms, so the input's bytes need not come back: signatures are
//! therefore always checked over the re-encoded value, never over the bytes received), and the
//! trust check refuses a forged seal without panicking.
#![no_main]

use libfuzzer_sys::fuzz_target;
use radsurf_proto::trust::{Gate, Identity, Roster, Windows};
use radsurf_proto::{decode, encode, DaemonStats, Message, Sealed, SignedPlan, SignedRecord};

fn round_trip<T>(data: &[u8]) -> Option<T>
where
    T: serde::Serialize + for<'de> serde::Deserialize<'de>,
{
    let v: T = decode(data).ok()?;
    let canonical = encode(&v);
    let again: T = decode(&canonical).expect("an encoding decodes");
    assert_eq!(encode(&again), canonical, "a value did not survive its own encoding");
    Some(v)
}

fuzz_target!(|data: &[u8]| {
    let _ = round_trip::<Message>(data);
    let _ = round_trip::<SignedPlan>(data);
    let _ = round_trip::<SignedRecord>(data);
    let _ = round_trip::<DaemonStats>(data);
    if let Some(s) = round_trip::<Sealed>(data) {
        let op = Identity::from_seed([1; 32]);
        let roster = Roster {
            swarm: "fuzz".into(),
            operator: op.public(),
            robots: vec![(1, Identity::from_seed([2; 32]).public())],
        }
        .sign(&op)
        .unwrap();
        let mut g = Gate::new(roster, Windows { max_age_s: 60.0, max_skew_s: 5.0 }).unwrap();
        assert!(g.open(&s, s.sent_at).is_err(), "a forged seal passed");
    }
});
