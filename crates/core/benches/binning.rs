//! Phase binning throughput (target: ≥ 20 million samples per second).
//!
//! `cargo bench -p terrastride-core --bench binning`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use terrastride_core::binner::{BinnerConfig, PhaseBinner};
use terrastride_core::phase::GaitPhase;
use terrastride_core::telemetry::{JointRole, ServoSample};

fn bench(c: &mut Criterion) {
    // One gait cycle of 18 servos at 200 Hz and 1 Hz gait: 3 600 samples, then the cycle closes.
    const PER_CYCLE: usize = 200;
    let offsets = vec![0.0, 180.0, 0.0, 180.0, 0.0, 180.0];
    let mut group = c.benchmark_group("phase_binning");
    group.throughput(Throughput::Elements((PER_CYCLE * 18) as u64));
    let mut binner = PhaseBinner::new(BinnerConfig::new(offsets)).unwrap();
    let mut cycle: i64 = 0;
    let roles = [JointRole::Coxa, JointRole::Femur, JointRole::Tibia];
    group.bench_function("push_18_servos_one_cycle", |b| {
        b.iter(|| {
            for i in 0..PER_CYCLE {
                let turns = cycle as f64 + i as f64 / PER_CYCLE as f64;
                let phase = GaitPhase::from_turns(turns);
                for leg in 0..6u8 {
                    for (r, &joint) in roles.iter().enumerate() {
                        let s = ServoSample {
                            time_s: turns + (leg as f64 * 3.0 + r as f64) * 1e-5,
                            leg,
                            joint,
                            load_nm: 0.3 + 0.01 * (i % 7) as f64,
                            position_rad: 0.0,
                        };
                        let _ = black_box(binner.push(&s, phase));
                    }
                }
            }
            let out = binner.close_through(cycle - 1);
            cycle += 1;
            black_box(out)
        })
    });
    group.finish();
}

criterion_group! {
    name = binning;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(binning);
