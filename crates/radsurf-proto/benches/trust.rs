//! What trust costs: signing a record, verifying one, and opening a sealed state message
//! (the per-message work of a robot's gate). `cargo bench -p radsurf-proto --bench trust`;
//! records verified per second per core is 1 / the `verify_record` time.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use radsurf_proto::trust::{Gate, Identity, Roster, Windows};
use radsurf_proto::{Message, Mode, Sealed, SignedRecord, State, WireRecord};

fn record(seq: u64) -> WireRecord {
    WireRecord {
        origin: 1,
        seq,
        t0: 10.0,
        t1: 11.0,
        p0: [5.0, 5.0],
        p1: [6.0, 5.0],
        counts: 7,
        chi: 1.0,
        standoff_m: 0.5,
        background_cps: 2.0,
    }
}

fn bench(c: &mut Criterion) {
    let op = Identity::from_seed([1; 32]);
    let me = Identity::from_seed([2; 32]);
    let roster = Roster {
        swarm: "bench".into(),
        operator: op.public(),
        robots: vec![(1, me.public())],
    }
    .sign(&op)
    .unwrap();
    let mut gate = Gate::new(
        roster,
        Windows {
            max_age_s: 1e12,
            max_skew_s: 1e12,
        },
    )
    .unwrap();
    c.bench_function("sign_record", |b| {
        b.iter(|| SignedRecord::sign(black_box(record(3)), "bench", &me))
    });
    let r = SignedRecord::sign(record(3), "bench", &me);
    c.bench_function("verify_record", |b| {
        b.iter(|| gate.check_record(black_box(&r)).unwrap())
    });
    let state = State {
        id: 1,
        t: 10.0,
        position: [5.0, 5.0],
        mode: Mode::Surveying,
        plan_version: 0,
        digest: [3; 32],
        versions: vec![(1, 100), (2, 90), (3, 95), (4, 80)],
        records: 365,
        fraction_at_target: 0.5,
        escapes: 0,
        refused: 0,
        equivocators: vec![],
        refused_plan: None,
        alarms: 0,
        changes: vec![],
    };
    let mut counter = 0u64;
    c.bench_function("seal_and_open_state", |b| {
        b.iter(|| {
            counter += 1;
            let s = Sealed::seal(
                Message::State(state.clone()),
                1,
                10.0,
                counter,
                "bench",
                &me,
            );
            gate.open(black_box(&s), 10.0).unwrap()
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
