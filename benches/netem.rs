//! Virtual-time link throughput: one `send` plus one `deliver` poll per message, in steady state with
//! hundreds of messages in flight. The simulator does this once per packet, so it must never be the
//! bottleneck of a step (target ≥ 10 M messages/s per core).
//!
//! Two measurements of the same loop: wall-clock time (criterion's default), and the benchmark thread's CPU
//! time (`CLOCK_THREAD_CPUTIME_ID`), which is the per-core cost even when other processes share the cores.

use std::hint::black_box;
use std::time::Duration;

use asyncshield::netem::{Link, Profile};
use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rustix::time::{ClockId, clock_gettime};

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

fn wall_clock(c: &mut Criterion) {
    link_throughput(c, "netem_link_wall");
}

fn thread_cpu(c: &mut Criterion<ThreadCpuTime>) {
    link_throughput(c, "netem_link_cpu");
}

/// Criterion measurement of the calling thread's CPU time, formatted like wall time.
struct ThreadCpuTime;

impl Measurement for ThreadCpuTime {
    type Intermediate = Duration;
    type Value = Duration;

    fn start(&self) -> Duration {
        thread_cpu_now()
    }
    fn end(&self, start: Duration) -> Duration {
        thread_cpu_now().saturating_sub(start)
    }
    fn add(&self, a: &Duration, b: &Duration) -> Duration {
        *a + *b
    }
    fn zero(&self) -> Duration {
        Duration::ZERO
    }
    fn to_f64(&self, value: &Duration) -> f64 {
        value.as_nanos() as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        const WALL: &WallTime = &WallTime;
        WALL.formatter()
    }
}

fn thread_cpu_now() -> Duration {
    let t = clock_gettime(ClockId::ThreadCPUTime);
    Duration::new(t.tv_sec as u64, t.tv_nsec as u32)
}

criterion_group!(wall, wall_clock);
criterion_group! {
    name = cpu;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = thread_cpu
}
criterion_main!(wall, cpu);
