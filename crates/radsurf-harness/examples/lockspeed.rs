//! Lockstep speed of the default scenario with 1 and 4 robots, every one of N runs sorted
//! (`cargo run --release -p radsurf-harness --example lockspeed -- 5`; `ROBOTS=4` for one
//! count). It uses only `lockstep::run`, whose interface has not changed, so the same file
//! builds at older commits to compare speeds before and after a change on one machine.
use radsurf_harness::lockstep::{self, Options};
use radsurf_sim::Scenario;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(3);
    let only: Option<usize> = std::env::var("ROBOTS").ok().and_then(|v| v.parse().ok());
    for robots in [1usize, 4]
        .into_iter()
        .filter(|r| only.is_none_or(|o| o == *r))
    {
        let s = Scenario::from_toml(radsurf_sim::DEFAULT_SCENARIO)
            .unwrap()
            .with_robot_count(robots)
            .unwrap();
        let mut rates = Vec::new();
        let mut sim = 0.0;
        for _ in 0..n {
            let o = lockstep::run(
                &s,
                &Options {
                    skip_settle: true,
                    ..Options::default()
                },
            )
            .unwrap();
            sim = o.sim_time_s;
            rates.push(o.sim_time_s / o.mission_wall_s.max(1e-9));
        }
        rates.sort_by(f64::total_cmp);
        println!("robots {robots} simulated {sim:.0} s; sim s per wall s {rates:.0?}");
    }
}
