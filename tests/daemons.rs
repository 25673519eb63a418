//! End to end: real `radsurfd` processes on loopback, watched by a Zenoh session of the
//! test's own. Every wait is on a condition with a generous bound, never a fixed sleep.

use radsurf_proto::trust::{Sig, SignedPlan};
use radsurf_proto::{decode, encode, Command, Message, Sealed};
use radsurf_system_tests::local_swarm::{all_complete_and_agree, Observer, Swarm};
use std::collections::BTreeSet;
use std::time::{Duration, Instant};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn four_robots_complete_with_equal_digests_and_shrug_off_garbage() {
    let mut swarm = Swarm::new("four", 4);
    let obs = Observer::new(&swarm).await;
    obs.wait_for("every robot's first state", Duration::from_secs(60), |g| {
        g.states.len() == 4
    })
    .await;
    // Garbage on every key expression, then an unsigned, a wrongly signed and a replayed
    // plan.
    let k = obs.keys.clone();
    for key in [
        k.state(77),
        k.records(77),
        k.requests(77),
        k.plan(77),
        k.command(),
        k.state(1),
        k.records(2),
    ] {
        obs.put(key.clone(), vec![0xde, 0xad, 0xbe, 0xef, 1, 2, 3])
            .await;
        obs.put(key, Vec::new()).await;
    }
    let base = swarm.initial_plan();
    let unsigned = SignedPlan {
        sig: Sig([0; 64]),
        ..swarm.plan(&base, Command::Pause)
    };
    obs.put(k.command(), encode(&unsigned)).await;
    let mut by_robot = swarm.plan(&base, Command::Pause);
    by_robot = SignedPlan::sign(
        by_robot.plan,
        by_robot.command,
        &swarm.swarm,
        &radsurf_system_tests::local_swarm::identity(1),
    );
    obs.put(k.command(), encode(&by_robot)).await;
    let good = swarm.plan(&base, Command::SetTarget(3.0));
    let version = good.plan.version;
    obs.put(k.command(), encode(&good)).await;
    obs.wait_for("the signed plan adopted", Duration::from_secs(30), |g| {
        (1..=4).all(|i| g.states.get(&i).is_some_and(|s| s.plan_version == version))
    })
    .await;
    obs.put(k.command(), encode(&good)).await;
    obs.wait_for(
        "four robots complete with equal digests",
        Duration::from_secs(240),
        all_complete_and_agree(&[1, 2, 3, 4]),
    )
    .await;
    for id in 1..=4 {
        assert!(swarm.alive(id), "robot {id} died");
    }
    // Every refusal was logged, and nobody adopted the forged pauses.
    let logs = swarm.logs();
    assert!(
        logs.contains("kind=\"undecodable\""),
        "no warning for garbage"
    );
    assert!(
        logs.contains("kind=\"bad_plan\""),
        "no warning for the unsigned plan"
    );
    assert!(
        logs.contains("not newer than the plan in force"),
        "no note of the replay"
    );
    assert!(!logs.contains("panicked"));
    assert!(obs
        .seen
        .lock()
        .unwrap()
        .states
        .values()
        .all(|s| s.plan_version == version && s.mode != radsurf_proto::Mode::Paused));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_robot_loses_nothing_and_catches_up_after_restart() {
    let mut swarm = Swarm::new("kill", 3);
    let obs = Observer::new(&swarm).await;
    obs.wait_for(
        "robot 2 to publish 40 records",
        Duration::from_secs(90),
        |g| g.published.get(&2).is_some_and(|s| s.len() >= 40),
    )
    .await;
    // A state robot 1 sent, which robot 2 accepted and saved: after robot 2's restart, a
    // replay of it must still be refused (the replay window survives the restart). Robot 2
    // accepted it once its state shows a record robot 1 published after it; it saved it once
    // its replay file was written after that.
    let (early, after) = {
        let g = obs.seen.lock().unwrap();
        let early = g
            .heard
            .iter()
            .rev()
            .find(|(k, _)| k == &obs.keys.state(1))
            .cloned()
            .expect("a state of robot 1 heard");
        let after = g
            .published
            .get(&1)
            .and_then(|s| s.iter().max().copied())
            .unwrap_or(0)
            + 2;
        (early, after)
    };
    obs.wait_for(
        "robot 2 to hold robot 1's newer records",
        Duration::from_secs(30),
        |g| {
            g.states
                .get(&2)
                .is_some_and(|s| s.versions.iter().any(|&(o, n)| o == 1 && n >= after))
        },
    )
    .await;
    let seen_at = std::time::SystemTime::now();
    let replay_file = swarm.dir.join("robot-2").join("replay.bin");
    let start = Instant::now();
    while !std::fs::metadata(&replay_file)
        .and_then(|m| m.modified())
        .is_ok_and(|t| t > seen_at)
    {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "robot 2 never saved its replay windows"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    swarm.kill9(2);
    // Its neighbours notice through liveliness (the token vanishes with the process).
    let start = Instant::now();
    while !std::fs::read_to_string(swarm.log(1))
        .unwrap_or_default()
        .contains("peer gone")
    {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "robot 1 never noticed robot 2's death"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let before: BTreeSet<u64> = obs
        .seen
        .lock()
        .unwrap()
        .published
        .get(&2)
        .cloned()
        .unwrap_or_default();
    // The others finish the mission without it.
    obs.wait_for(
        "robots 1 and 3 complete with equal digests",
        Duration::from_secs(240),
        all_complete_and_agree(&[1, 3]),
    )
    .await;
    // Every record robot 2 published before the kill is in robot 1's map.
    // Every batch is a reply on the same key: no consolidation, or only the last one stays.
    let replies = obs
        .session
        .get(obs.keys.snapshot_query(1))
        .consolidation(zenoh::query::ConsolidationMode::None)
        .await
        .unwrap();
    let mut held = BTreeSet::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            if let Ok(Sealed {
                message: Message::Records(rs),
                ..
            }) = decode::<Sealed>(&sample.payload().to_bytes())
            {
                held.extend(
                    rs.iter()
                        .filter(|r| r.record.origin == 2)
                        .map(|r| r.record.seq),
                );
            }
        }
    }
    let lost: Vec<&u64> = before.difference(&held).collect();
    assert!(lost.is_empty(), "records of robot 2 lost: {lost:?}");
    // Restarted from its journal and its peers, robot 2 reaches the others' digest.
    swarm.start(2);
    obs.wait_for(
        "the restarted robot to agree",
        Duration::from_secs(90),
        |g| {
            let d: Vec<_> = [1u32, 2, 3]
                .iter()
                .filter_map(|i| g.states.get(i))
                .map(|s| s.digest)
                .collect();
            d.len() == 3
                && d.windows(2).all(|w| w[0] == w[1])
                && g.states[&2].records as usize >= before.len()
        },
    )
    .await;
    assert!(
        std::fs::read_to_string(swarm.log(2))
            .unwrap()
            .contains("restored"),
        "restart not logged"
    );
    let before = replayed(&obs, 2).await;
    obs.put(early.0.clone(), early.1.clone()).await;
    let start = Instant::now();
    loop {
        if replayed(&obs, 2).await > before {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "robot 2 did not refuse a replay of a message it had accepted before its restart"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_region_retask_reaches_every_robot_even_one_that_was_down() {
    let mut swarm = Swarm::new("retask", 3);
    let obs = Observer::new(&swarm).await;
    obs.wait_for(
        "robot 3 to publish 20 records",
        Duration::from_secs(90),
        |g| g.published.get(&3).is_some_and(|s| s.len() >= 20),
    )
    .await;
    swarm.kill9(3);
    let left_half = vec![[0.0, 0.0], [20.0, 0.0], [20.0, 40.0], [0.0, 40.0]];
    let cmd = swarm.plan(&swarm.initial_plan(), Command::SetRegion(left_half));
    let v = cmd.plan.version;
    obs.put(obs.keys.command(), encode(&cmd)).await;
    obs.wait_for(
        "robots 1 and 2 on the new plan",
        Duration::from_secs(30),
        |g| {
            [1u32, 2]
                .iter()
                .all(|i| g.states.get(i).is_some_and(|s| s.plan_version == v))
        },
    )
    .await;
    // Robot 3 was down when the command went out; it hears the plan from its peers.
    swarm.start(3);
    obs.wait_for("robot 3 on the new plan", Duration::from_secs(60), |g| {
        g.states.get(&3).is_some_and(|s| s.plan_version == v)
    })
    .await;
    obs.wait_for(
        "the new region mapped, all agreeing",
        Duration::from_secs(240),
        all_complete_and_agree(&[1, 2, 3]),
    )
    .await;
    let g = obs.seen.lock().unwrap();
    for s in g.states.values() {
        assert!(
            s.position[0] <= 20.0 + 1e-6,
            "robot {} outside the new region at {:?}",
            s.id,
            s.position
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn persistent_monitoring_is_entered_and_left_by_signed_command() {
    let swarm = Swarm::new("persist", 2);
    let obs = Observer::new(&swarm).await;
    obs.wait_for("both robots' first state", Duration::from_secs(60), |g| {
        g.states.len() == 2
    })
    .await;
    let on = swarm.plan(&swarm.initial_plan(), Command::SetPersistent(true));
    obs.put(obs.keys.command(), encode(&on)).await;
    // Complete, they patrol: in mode patrolling, and still measuring.
    obs.wait_for("both robots patrolling", Duration::from_secs(240), |g| {
        (1..=2).all(|i| {
            g.states.get(&i).is_some_and(|s| {
                s.plan_version == on.plan.version && s.mode == radsurf_proto::Mode::Patrolling
            })
        })
    })
    .await;
    let before = obs
        .seen
        .lock()
        .unwrap()
        .published
        .get(&1)
        .map_or(0, BTreeSet::len);
    obs.wait_for(
        "robot 1 measuring on patrol",
        Duration::from_secs(60),
        |g| g.published.get(&1).map_or(0, BTreeSet::len) >= before + 50,
    )
    .await;
    // Off: they finish and rest, and their maps agree.
    let base = on.plan.clone();
    let off = swarm.plan(&base, Command::SetPersistent(false));
    assert!(off.plan.version > on.plan.version);
    obs.put(obs.keys.command(), encode(&off)).await;
    obs.wait_for(
        "both complete with equal digests after leaving persistent monitoring",
        Duration::from_secs(240),
        all_complete_and_agree(&[1, 2]),
    )
    .await;
    assert!(!swarm.logs().contains("panicked"));
}

/// Replays robot `id` has refused so far, from its stats queryable (0 if it does not answer).
async fn replayed(obs: &Observer, id: u32) -> u64 {
    obs.refusals(id).await.get("replayed").copied().unwrap_or(0)
}
