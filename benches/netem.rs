//! Virtual-time link throughput: one `send` plus one `deliver` poll per message, in steady state with
//! hundreds of messages in flight. The simulator does this once per packet, so it must never be the
//! bottleneck of a step (target ≥ 10 M messages/s per core).
//!
//! Two measurements of the same loop: wall-clock time (criterion's default), and the benchmark thread's CPU
//! time (`CLOCK_THREAD_CPUTIME_ID`), which is the per-core cost even when other processes share the cores.

mod on_cpu;

use std::hint::black_box;

use asyncshield::netem::{Link, Profile};
use criterion::measurement::Measurement;
use criterion::{Criterion, Throughput};

/// Messages are sent every millisecond of virtual time: with `mixed` (mean delay 0.28 s, spikes to 1.5 s)
/// about 240 are in flight at any moment.
const STEP_NS: i64 = 1_000_000;

fn link_throughput<M: Measurement>(c: &mut Criterion<M>, group_name: &str) {
    let mut group = c.benchmark_group(group_name);
    group.throughput(Throughput::Elements(1));
    for name in ["mixed", "ideal", "jitter"] {
        let profile = Profile::preset(name).expect("shipped preset");
        let mut link: Link<u64> = Link::new(&profile, 1);
        let mut now_ns = 0i64;
        let mut seq = 0u64;
        // Warm up to steady state so the queue neither grows nor allocates during measurement.
        for _ in 0..10_000 {
            now_ns += STEP_NS;
            seq += 1;
            link.send(now_ns, seq);
            link.deliver(now_ns).for_each(drop);
        }
        group.bench_function(format!("send_deliver/{name}"), |b| {
            b.iter(|| {
                now_ns += STEP_NS;
                seq += 1;
                black_box(link.send(now_ns, black_box(seq)));
                for msg in link.deliver(now_ns) {
                    black_box(msg);
                }
            });
        });
    }
    group.finish();
}

on_cpu::wall_and_cpu_main!(link_throughput, "netem_link_wall", "netem_link_cpu");
