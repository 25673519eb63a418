//! The test plays the attacker, as an outsider would: a Zenoh session of its own on the
//! swarm's loopback mesh, holding no key of the roster (Mallory's key is not in it), and, in
//! one case, the key of a compromised roster robot that runs no daemon. Every message is
//! forged from the real types of `radsurf-proto`. The robots must refuse every one, count and
//! log it, keep their plan and their map exactly as an undisturbed run makes them (the same
//! records, byte for byte, as the robots published them), stay within twice their resident
//! memory under a flood, and finish the mission.

use radsurf_proto::trust::{Gate, Identity, Sig, SignedRoster, Windows};
use radsurf_proto::{
    decode, encode, Command, DaemonStats, Message, Mode, Range, Sealed, SignedPlan, SignedRecord,
    State, WireRecord,
};
use radsurf_system_tests::local_swarm::{
    all_complete_and_agree, identity, operator, Observer, Swarm,
};
use radsurf_system_tests::{radsurf, show};
use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

/// A key pair that is in no roster.
fn mallory() -> Identity {
    Identity::from_seed([0x66; 32])
}

/// The compromised roster robot: enrolled, no daemon, its key in the test's hands.
const ROGUE: u32 = 9;

fn state(id: u32, t: f64) -> State {
    State {
        id,
        t,
        position: [20.0, 20.0],
        mode: Mode::Surveying,
        plan_version: u64::MAX,
        digest: [0; 32],
        versions: vec![(1, 1_000_000)],
        records: 0,
        fraction_at_target: 0.0,
        escapes: 0,
        refused: 0,
        equivocators: vec![],
        refused_plan: None,
        alarms: 0,
        changes: vec![],
    }
}

fn record(origin: u32, seq: u64, counts: u64) -> WireRecord {
    WireRecord {
        origin,
        seq,
        t0: 1.0,
        t1: 2.0,
        p0: [20.0, 20.0],
        p1: [21.0, 20.0],
        counts,
        chi: 1.0,
        standoff_m: 0.5,
        background_cps: 2.0,
    }
}

/// Every daemon's telemetry, from its stats queryable, as the robots sealed it.
async fn stats(obs: &Observer, ids: &[u32]) -> BTreeMap<u32, DaemonStats> {
    let mut out = BTreeMap::new();
    for &id in ids {
        if let Some(st) = obs.stats(id).await {
            out.insert(id, st);
        }
    }
    out
}

fn refusals(st: &DaemonStats) -> BTreeMap<String, u64> {
    st.refusals.iter().cloned().collect()
}

/// Robot `id`'s map as its snapshot queryable serves it.
async fn snapshot(obs: &Observer, id: u32) -> Vec<SignedRecord> {
    let replies = obs
        .session
        .get(obs.keys.snapshot_query(id))
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(Duration::from_secs(10))
        .await
        .unwrap();
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            if let Ok(Sealed {
                message: Message::Records(rs),
                ..
            }) = decode::<Sealed>(&sample.payload().to_bytes())
            {
                out.extend(rs);
            }
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forged_replayed_and_flooded_messages_change_nothing() {
    // At 10x the mission lasts about a minute of wall time (about 140 records per robot): the
    // attack starts once each robot has published 40, and it and the flood hit robots at work.
    let mut swarm = Swarm::build("attack", 3, &[ROGUE], &[], 10.0);
    let obs = Observer::new(&swarm).await;
    let k = obs.keys.clone();
    let name = swarm.swarm.clone();
    obs.wait_for(
        "every robot's state and 40 records of each",
        Duration::from_secs(90),
        |g| {
            g.states.len() == 3
                && (1..=3).all(|i| g.published.get(&i).is_some_and(|s| s.len() >= 40))
        },
    )
    .await;
    // Resident memory at work, undisturbed.
    let rest: BTreeMap<u32, f64> = (1..=3).map(|i| (i, swarm.rss_mb(i))).collect();
    let now = swarm.now();
    let base = swarm.initial_plan();

    // 1. Plans: unsigned, signed by Mallory, a robot's seal around a forged plan, the end of
    //    the version range (signed by Mallory, and even by the real operator), a plan that
    //    would shrink the region to a 1 m triangle signed by Mallory.
    let mut recall = base.apply(&Command::Recall);
    recall.version = u64::MAX / 2;
    let unsigned = SignedPlan {
        plan: recall.clone(),
        command: Command::Recall,
        sig: Sig([0; 64]),
    };
    obs.put(k.command(), encode(&unsigned)).await;
    let by_mallory = SignedPlan::sign(recall.clone(), Command::Recall, &name, &mallory());
    obs.put(k.command(), encode(&by_mallory)).await;
    let mut locked = base.apply(&Command::Pause);
    locked.version = u64::MAX;
    obs.put(
        k.command(),
        encode(&SignedPlan::sign(
            locked.clone(),
            Command::Pause,
            &name,
            &mallory(),
        )),
    )
    .await;
    obs.put(
        k.command(),
        encode(&SignedPlan::sign(
            locked,
            Command::Pause,
            &name,
            &operator(),
        )),
    )
    .await;
    let mut tiny = base.apply(&Command::SetRegion(vec![
        [0.0, 0.0],
        [1.0, 0.0],
        [0.0, 1.0],
    ]));
    tiny.version = (now * 1000.0) as u64;
    let tiny = SignedPlan::sign(tiny, Command::Recall, &name, &mallory());
    for sender in [1, 2, ROGUE] {
        let m = Sealed::seal(
            Message::Plan(tiny.clone()),
            sender,
            now,
            0,
            &name,
            &mallory(),
        );
        obs.put(k.plan(sender), encode(&m)).await;
    }
    // The compromised robot can seal, but not sign plans.
    let rogue_plan = Sealed::seal(Message::Plan(tiny), ROGUE, now, 1, &name, &identity(ROGUE));
    obs.put(k.plan(ROGUE), encode(&rogue_plan)).await;

    // 2. Ghost states (robot 7 is in no roster; robot 1's state signed by Mallory), and a
    //    state put on another robot's key.
    for (sender, key_of) in [(7, 7), (1, 1), (2, 3)] {
        let m = Sealed::seal(
            Message::State(state(sender, now)),
            sender,
            now,
            5,
            &name,
            &mallory(),
        );
        obs.put(k.state(key_of), encode(&m)).await;
    }

    // 3. Records of other origins: robot 1's at sequence 1 000 000 with 500 000 counts, a
    //    robot 77's, each in a seal of Mallory's; and a real record of robot 2 moved 0.5 s
    //    earlier, in the compromised robot's valid seal (so only the record's own signature
    //    can stop it); the compromised robot's request for everything, in the name of 1.
    let huge = SignedRecord::sign(record(1, 1_000_000, 500_000), &name, &mallory());
    let ghost = SignedRecord::sign(record(77, 0, 10), &name, &mallory());
    for (sender, rs) in [(1, vec![huge]), (77, vec![ghost])] {
        let m = Sealed::seal(Message::Records(rs), sender, now, 6, &name, &mallory());
        obs.put(k.records(sender), encode(&m)).await;
    }
    let real = {
        let g = obs.seen.lock().unwrap();
        *g.records.range((2, 0)..(3, 0)).next().unwrap().1
    };
    let mut moved = real;
    moved.record.t0 -= 0.5;
    let m = Sealed::seal(
        Message::Records(vec![moved]),
        ROGUE,
        now,
        2,
        &name,
        &identity(ROGUE),
    );
    obs.put(k.records(ROGUE), encode(&m)).await;
    let posing = Sealed::seal(
        Message::Request {
            from: 1,
            to: 2,
            ranges: vec![Range {
                origin: 2,
                from: 0,
                to: u64::MAX,
            }],
        },
        ROGUE,
        now,
        3,
        &name,
        &identity(ROGUE),
    );
    obs.put(k.requests(ROGUE), encode(&posing)).await;

    // 4. Replays of real messages, as heard.
    let heard: Vec<(String, Vec<u8>)> = obs.seen.lock().unwrap().heard.clone();
    assert!(heard.len() > 20, "only {} messages heard", heard.len());
    for (key, bytes) in heard.iter().rev().take(200) {
        obs.put(key.clone(), bytes.clone()).await;
    }

    // 5. The compromised robot equivocates: two different records under (ROGUE, 0), both
    //    validly signed. One is kept by the fixed rule; the robot is flagged.
    let e1 = SignedRecord::sign(record(ROGUE, 0, 3), &name, &identity(ROGUE));
    let e2 = SignedRecord::sign(record(ROGUE, 0, 4), &name, &identity(ROGUE));
    for (c, r) in [(10, e1), (11, e2)] {
        let m = Sealed::seal(
            Message::Records(vec![r]),
            ROGUE,
            swarm.now(),
            c,
            &name,
            &identity(ROGUE),
        );
        obs.put(k.records(ROGUE), encode(&m)).await;
    }

    // 6. A flood for a minute: garbage of every size and forged sealed messages on every
    //    key, while the robots map.
    let mapped_before: usize = obs
        .seen
        .lock()
        .unwrap()
        .published
        .values()
        .map(BTreeSet::len)
        .sum();
    let flood_until = Instant::now() + Duration::from_secs(60);
    let mut n = 0u64;
    let keys = [
        k.state(1),
        k.records(2),
        k.requests(3),
        k.plan(1),
        k.command(),
    ];
    while Instant::now() < flood_until {
        for key in &keys {
            let forged = Sealed::seal(
                Message::State(state(1, swarm.now())),
                1,
                swarm.now(),
                n,
                &name,
                &mallory(),
            );
            obs.put(key.clone(), encode(&forged)).await;
            let size = (n as usize * 997) % 50_000;
            obs.put(key.clone(), vec![(n % 251) as u8; size]).await;
            n += 1;
        }
    }
    let flooded: BTreeMap<u32, f64> = (1..=3).map(|i| (i, swarm.rss_mb(i))).collect();
    let mapped_after: usize = obs
        .seen
        .lock()
        .unwrap()
        .published
        .values()
        .map(BTreeSet::len)
        .sum();
    eprintln!("{n} forged and {n} garbage messages in 60 s over 5 keys; resident MB at work {rest:?}, after the flood {flooded:?}; records published before {mapped_before}, after {mapped_after}");
    // They kept mapping: 100 more records, or the mission ended (complete robots rest at the
    // rally point and measure no more; at 10x it can end within the minute).
    let ended = {
        let g = obs.seen.lock().unwrap();
        (1..=3).all(|i| g.states.get(&i).is_some_and(|s| s.mode == Mode::Complete))
    };
    assert!(
        mapped_after > mapped_before + 100 || ended,
        "the robots stopped mapping under the flood: {mapped_before} -> {mapped_after} records"
    );

    // The mission goes on and ends, every map agreeing.
    obs.wait_for(
        "three robots complete with equal digests",
        Duration::from_secs(240),
        all_complete_and_agree(&[1, 2, 3]),
    )
    .await;
    for id in 1..=3 {
        assert!(swarm.alive(id), "robot {id} died");
        assert!(
            flooded[&id] < 2.0 * rest[&id].max(10.0),
            "robot {id} grew from {:.1} MB at rest to {:.1} MB under the flood",
            rest[&id],
            flooded[&id]
        );
    }

    // Plans unchanged: nobody adopted anything (the operator sent nothing valid).
    let states: Vec<State> = obs.seen.lock().unwrap().states.values().cloned().collect();
    assert_eq!(states.len(), 3, "{states:?}");
    for s in &states {
        assert_eq!(s.plan_version, 0, "robot {} adopted a plan", s.id);
        assert_eq!(s.mode, Mode::Complete);
    }
    // Maps: exactly the records the robots published, as they published them, and each
    // verifies under its origin's roster key; the compromised robot's equivocation kept one.
    let roster =
        SignedRoster::from_toml(&std::fs::read_to_string(swarm.dir.join("roster.toml")).unwrap())
            .unwrap();
    let gate = Gate::new(
        roster,
        Windows {
            max_age_s: 1e9,
            max_skew_s: 1e9,
        },
    )
    .unwrap();
    let held = snapshot(&obs, 1).await;
    let (published, heard_records) = {
        let g = obs.seen.lock().unwrap();
        (g.published.clone(), g.records.clone())
    };
    let mut by_origin: BTreeMap<u32, BTreeSet<u64>> = BTreeMap::new();
    for r in &held {
        gate.check_record(r).expect("every record held verifies");
        by_origin
            .entry(r.record.origin)
            .or_default()
            .insert(r.record.seq);
        if r.record.origin != ROGUE {
            if let Some(h) = heard_records.get(&(r.record.origin, r.record.seq)) {
                assert_eq!(h, r, "a record held is not as its origin published it");
            }
        }
    }
    assert!(!by_origin.contains_key(&77));
    assert!(by_origin[&1].iter().all(|&s| s < 1_000_000));
    for id in 1..=3 {
        // Every record a robot published (as far as the test heard), and nothing else: its
        // own numbers, from 0 without a gap.
        let held = &by_origin[&id];
        assert!(
            held.is_superset(&published[&id]),
            "robot {id}: records lost"
        );
        assert!(
            held.iter().copied().eq(0..held.len() as u64),
            "robot {id}: the map holds other records than it published"
        );
    }
    assert_eq!(by_origin.get(&ROGUE).map(BTreeSet::len), Some(1));
    assert!(
        held.iter().any(|r| r == &real),
        "the real record was replaced"
    );

    // Every kind was refused and counted (the daemons' stats) and logged.
    let st = stats(&obs, &[1, 2, 3]).await;
    let mut all: BTreeMap<String, u64> = BTreeMap::new();
    for s in st.values() {
        for (kind, n) in refusals(s) {
            *all.entry(kind).or_default() += n;
        }
    }
    for kind in [
        "bad_plan",
        "future",
        "unknown_sender",
        "bad_signature",
        "wrong_key",
        "bad_record",
        "impersonation",
        "replayed",
        "undecodable",
        "equivocation",
    ] {
        assert!(
            all.get(kind).is_some_and(|n| *n > 0),
            "no `{kind}` refusal counted: {all:?}"
        );
    }
    let logs = swarm.logs();
    for kind in ["bad_plan", "unknown_sender", "bad_record", "replayed"] {
        assert!(
            logs.contains(&format!("kind=\"{kind}\"")),
            "no `{kind}` refusal logged"
        );
    }
    assert!(
        logs.contains("were not logged"),
        "the flood's log was not rate limited"
    );
    let lines = logs.lines().count();
    assert!(lines < 5_000, "{lines} log lines: not rate limited");

    // The operator's status shows the compromised robot flagged.
    let o = radsurf(&[
        "status",
        "--swarm-dir",
        swarm.dir.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", show(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 3, "{v}");
    assert!(
        rows.iter().all(|r| r["equivocators"]
            .as_array()
            .is_some_and(|e| e.contains(&ROGUE.into()))),
        "{v}"
    );
    let table = radsurf(&["status", "--swarm-dir", swarm.dir.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(text.contains("in sync"), "{text}");
}
