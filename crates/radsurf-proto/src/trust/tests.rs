use super::*;
use crate::{decode, Mode, Range, State};
use proptest::prelude::*;

fn id(b: u8) -> Identity {
    Identity::from_seed([b; 32])
}

fn roster() -> SignedRoster {
    Roster {
        swarm: "test".into(),
        operator: id(100).public(),
        robots: vec![(2, id(2).public()), (1, id(1).public())],
    }
    .sign(&id(100))
    .unwrap()
}

fn gate() -> Gate {
    Gate::new(
        roster(),
        Windows {
            max_age_s: 60.0,
            max_skew_s: 5.0,
        },
    )
    .unwrap()
}

fn record(origin: u32, seq: u64) -> WireRecord {
    WireRecord {
        origin,
        seq,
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

fn state(id: u32) -> Message {
    Message::State(State {
        id,
        t: 10.0,
        position: [1.0, 2.0],
        mode: Mode::Surveying,
        plan_version: 0,
        digest: [0; 32],
        versions: vec![],
        records: 0,
        fraction_at_target: 0.0,
        escapes: 0,
        refused: 0,
        equivocators: vec![],
        refused_plan: None,
        alarms: 0,
        changes: vec![],
    })
}

#[test]
fn signatures_match_rfc_8032_test_1() {
    // RFC 8032 section 7.1, TEST 1: the empty message.
    let k = Identity::from_hex("9d61b19deffd5a60ba844af492ec2cc44449c5697b326919703bac031cae7f60")
        .unwrap();
    assert_eq!(
        k.public().to_hex(),
        "d75a980182b10ab7d54bfed3c964073a0ee172f3daa62325af021a68f707511a"
    );
    assert_eq!(
        hex(&k.sign(b"").0),
        "e5564300c360ac729086e2cc806e828a84877f1eb8e5d974d873e065224901555fb8821590a33bacc61e39701cf9b46bd25bf5f0595bbe24655141438e7a100b"
    );
}

#[test]
fn a_roster_file_round_trips_and_refuses_tampering() {
    let r = roster();
    assert_eq!(r.roster.robots[0].0, 1, "sorted by id when signed");
    let text = r.to_toml();
    assert_eq!(SignedRoster::from_toml(&text).unwrap(), r);
    // Another robot's key swapped in: the signature no longer verifies.
    let tampered = text.replace(&id(2).public().to_hex(), &id(9).public().to_hex());
    assert_eq!(
        SignedRoster::from_toml(&tampered),
        Err(TrustError::RosterSignature)
    );
    assert!(matches!(
        SignedRoster::from_toml("swarm = 3"),
        Err(TrustError::RosterSyntax(_))
    ));
    assert!(matches!(
        SignedRoster::from_toml(&text.replace("signature = \"", "signature = \"zz")),
        Err(TrustError::RosterSyntax(_))
    ));
    // Content errors are named.
    let twice = Roster {
        swarm: "test".into(),
        operator: id(100).public(),
        robots: vec![(1, id(1).public()), (1, id(2).public())],
    };
    assert!(
        matches!(twice.sign(&id(100)), Err(TrustError::RosterInvalid(m)) if m.contains("twice"))
    );
    let by_other = Roster {
        swarm: "test".into(),
        operator: id(100).public(),
        robots: vec![],
    };
    assert!(by_other.sign(&id(5)).is_err());
    let bad_name = Roster {
        swarm: "a/b".into(),
        operator: id(100).public(),
        robots: vec![],
    };
    assert!(bad_name.sign(&id(100)).is_err());
}

#[test]
fn sealed_messages_pass_once_and_forgeries_never() {
    let mut g = gate();
    let s = Sealed::seal(state(1), 1, 10.0, 0, "test", &id(1));
    assert_eq!(g.open(&s, 10.0), Ok(()));
    assert_eq!(g.open(&s, 10.5), Err(Refused::Replayed(1)));
    // Same time, next counter: fine.
    let s2 = Sealed::seal(state(1), 1, 10.0, 1, "test", &id(1));
    assert_eq!(g.open(&s2, 10.5), Ok(()));
    // Out of order within the window: fine, once.
    let s0 = Sealed::seal(state(1), 1, 9.0, 7, "test", &id(1));
    assert_eq!(g.open(&s0, 10.5), Ok(()));
    assert_eq!(g.open(&s0, 10.5), Err(Refused::Replayed(1)));
    // Signed by someone else, unknown sender, altered, other swarm.
    let wrong = Sealed::seal(state(1), 1, 11.0, 0, "test", &id(2));
    assert_eq!(g.open(&wrong, 11.0), Err(Refused::BadSignature(1)));
    let ghost = Sealed::seal(state(7), 7, 11.0, 0, "test", &id(7));
    assert_eq!(g.open(&ghost, 11.0), Err(Refused::UnknownSender(7)));
    let mut altered = Sealed::seal(state(1), 1, 11.0, 3, "test", &id(1));
    altered.counter = 4;
    assert_eq!(g.open(&altered, 11.0), Err(Refused::BadSignature(1)));
    let other_swarm = Sealed::seal(state(1), 1, 11.0, 5, "prod", &id(1));
    assert_eq!(g.open(&other_swarm, 11.0), Err(Refused::BadSignature(1)));
    // Stale and future.
    let old = Sealed::seal(state(1), 1, 1.0, 9, "test", &id(1));
    assert!(matches!(g.open(&old, 100.0), Err(Refused::Stale { .. })));
    let ahead = Sealed::seal(state(1), 1, 200.0, 9, "test", &id(1));
    assert!(matches!(g.open(&ahead, 100.0), Err(Refused::Future { .. })));
    let nan = Sealed::seal(state(1), 1, f64::NAN, 9, "test", &id(1));
    assert!(matches!(g.open(&nan, 100.0), Err(Refused::Future { .. })));
    assert_eq!(g.refusals()["replayed"], 2);
    assert_eq!(g.refusals()["bad_signature"], 3);
}

#[test]
fn the_replay_window_is_bounded_and_survives_a_restart() {
    let mut g = gate();
    let n = REPLAY_WINDOW as u64 + 100;
    for c in 0..n {
        let s = Sealed::seal(state(2), 2, 20.0, c, "test", &id(2));
        assert_eq!(g.open(&s, 20.0), Ok(()));
    }
    assert!(g.replay_state()[&2].seen.len() <= REPLAY_WINDOW);
    // Below the floor: refused though never seen (it is older than anything remembered).
    let early = Sealed::seal(state(2), 2, 19.0, 0, "test", &id(2));
    assert_eq!(g.open(&early, 20.0), Err(Refused::Replayed(2)));
    // A restarted gate given the persisted windows still refuses the replay.
    let persisted = encode(g.replay_state());
    let mut h = gate();
    h.restore_replay(decode(&persisted).unwrap());
    let again = Sealed::seal(state(2), 2, 20.0, n - 1, "test", &id(2));
    assert_eq!(h.open(&again, 20.0), Err(Refused::Replayed(2)));
}

#[test]
fn records_verify_under_their_origin_only() {
    let g = gate();
    let r = SignedRecord::sign(record(1, 5), "test", &id(1));
    assert_eq!(g.check_record(&r), Ok(()));
    let mut moved = r;
    moved.record.t0 -= 0.5;
    assert_eq!(
        g.check_record(&moved),
        Err(Refused::BadRecord { origin: 1, seq: 5 })
    );
    let by_peer = SignedRecord::sign(record(1, 5), "test", &id(2));
    assert!(g.check_record(&by_peer).is_err());
    let ghost = SignedRecord::sign(record(77, 0), "test", &id(77));
    assert_eq!(g.check_record(&ghost), Err(Refused::UnknownOrigin(77)));
}

#[test]
fn plans_are_the_operators_and_cannot_come_from_the_future() {
    let mut g = gate();
    let plan = |version| Plan {
        version,
        region: vec![[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]],
        focus: None,
        target_bits: 3.0,
        paused: true,
        recalled: false,
        persistent: false,
    };
    let ok = SignedPlan::sign(plan(50_000), Command::Pause, "test", &id(100));
    assert_eq!(g.check_plan(&ok, 50.0, true), Ok(()));
    // Old: a relayed plan is fine (a robot back from a long outage), a direct command stale.
    assert_eq!(g.check_plan(&ok, 500.0, false), Ok(()));
    assert!(matches!(
        g.check_plan(&ok, 500.0, true),
        Err(Refused::Stale { .. })
    ));
    let by_robot = SignedPlan::sign(plan(50_000), Command::Pause, "test", &id(1));
    assert_eq!(
        g.check_plan(&by_robot, 50.0, false),
        Err(Refused::BadPlan(50_000))
    );
    // The end of the version range is far in the future, for everyone.
    let locked = SignedPlan::sign(plan(u64::MAX), Command::Pause, "test", &id(100));
    assert!(matches!(
        g.check_plan(&locked, 50.0, false),
        Err(Refused::Future { .. })
    ));
    assert_eq!(plan_version(50.0, 7), 50_000);
    assert_eq!(plan_version(0.001, 7), 8);
    assert_eq!(plan_version(f64::NAN, 7), 8);
}

#[test]
fn a_shared_memo_verifies_once_and_never_accepts_more() {
    let memo = VerifyMemo::default();
    let (mut a, mut b) = (gate(), gate());
    a.share_memo(memo.clone());
    b.share_memo(memo.clone());
    let s = Sealed::seal(state(1), 1, 10.0, 0, "test", &id(1));
    assert_eq!(a.open(&s, 10.0), Ok(()));
    assert_eq!(memo.0.lock().unwrap().len(), 1);
    assert_eq!(
        b.open(&s, 10.0),
        Ok(()),
        "the other gate accepts it from the memo"
    );
    // The same signature on other content, or claimed by another sender, is no hit.
    let mut other = s.clone();
    other.counter = 1;
    assert_eq!(b.open(&other, 10.0), Err(Refused::BadSignature(1)));
    let mut moved = s.clone();
    moved.sender = 2;
    assert_eq!(b.open(&moved, 10.0), Err(Refused::BadSignature(2)));
    // Each gate keeps its own replay window.
    assert_eq!(b.open(&s, 10.0), Err(Refused::Replayed(1)));
}

#[test]
fn a_vouching_identity_fills_the_memo_with_exactly_what_it_signed() {
    let memo = VerifyMemo::default();
    let mut me = id(1);
    me.vouch_into(memo.clone());
    let r = SignedRecord::sign(record(1, 0), "test", &me);
    assert_eq!(
        r,
        SignedRecord::sign(record(1, 0), "test", &id(1)),
        "same signature"
    );
    assert_eq!(memo.0.lock().unwrap().len(), 1);
    let mut g = gate();
    g.share_memo(memo.clone());
    assert_eq!(g.check_record(&r), Ok(()));
    // Other bytes under a signature it made are verified (and refused), not taken from the
    // memo.
    let mut other = r;
    other.record.counts += 1;
    assert!(g.check_record(&other).is_err());
    let s = Sealed::seal(state(1), 1, 10.0, 0, "test", &me);
    assert_eq!(g.open(&s, 10.0), Ok(()));
    let mut moved = s.clone();
    moved.sent_at = 11.0;
    assert_eq!(g.open(&moved, 11.0), Err(Refused::BadSignature(1)));
    assert_eq!(memo.0.lock().unwrap().len(), 2);
}

#[test]
fn signed_messages_have_fixed_sizes() {
    // A seal adds the sender, time, counter (varints; the time as 8 bytes) and 64 bytes.
    let m = Message::Request {
        from: 1,
        to: 2,
        ranges: vec![Range {
            origin: 1,
            from: 0,
            to: 5,
        }],
    };
    let plain = encode(&m).len();
    let sealed = encode(&Sealed::seal(m, 1, 2.0, 3, "test", &id(1))).len();
    assert_eq!(sealed, plain + 1 + 8 + 1 + 64);
    let r = SignedRecord::sign(record(1, 5), "test", &id(1));
    assert_eq!(encode(&r).len(), encode(&r.record).len() + 64);
}

proptest! {
    #[test]
    fn sealed_round_trip(sender in 1u32..3, t in 0.0f64..1e6, c in any::<u64>(), seq in any::<u64>()) {
        let rec = SignedRecord::sign(record(sender, seq), "test", &id(sender as u8));
        let s = Sealed::seal(Message::Records(vec![rec]), sender, t, c, "test", &id(sender as u8));
        let back: Sealed = decode(&encode(&s)).unwrap();
        prop_assert_eq!(&back, &s);
        let mut g = gate();
        prop_assert_eq!(g.open(&back, t), Ok(()));
        prop_assert_eq!(g.check_record(&rec), Ok(()));
    }

    #[test]
    fn any_flipped_bit_breaks_the_seal(bit in 0usize..(8 * 40)) {
        let s = Sealed::seal(state(1), 1, 10.0, 0, "test", &id(1));
        let mut bytes = encode(&s);
        let i = 1 + bit / 8;
        prop_assume!(i < bytes.len());
        bytes[i] ^= 1 << (bit % 8);
        if let Ok(t) = decode::<Sealed>(&bytes) {
            let mut g = gate();
            prop_assert!(g.open(&t, 10.0).is_err());
        }
    }
}
