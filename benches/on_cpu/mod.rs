//! A criterion measurement of the benchmark thread's CPU time, shared by the benches that report it beside
//! wall-clock time: on this shared machine, CPU time is what a busy neighbour does not inflate.

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use rustix::time::{ClockId, clock_gettime};

/// Criterion measurement of the benchmark thread's CPU time (`CLOCK_THREAD_CPUTIME_ID`), in nanoseconds.
pub struct OnCpuTime;

fn thread_cpu_ns() -> u64 {
    let t = clock_gettime(ClockId::ThreadCPUTime);
    t.tv_sec as u64 * 1_000_000_000 + t.tv_nsec as u64
}

impl Measurement for OnCpuTime {
    type Intermediate = u64;
    type Value = u64;

    fn start(&self) -> u64 {
        thread_cpu_ns()
    }

    fn end(&self, started: u64) -> u64 {
        thread_cpu_ns().saturating_sub(started)
    }

    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }

    fn zero(&self) -> u64 {
        0
    }

    fn to_f64(&self, value: &u64) -> f64 {
        *value as f64
    }

    fn formatter(&self) -> &dyn ValueFormatter {
        // Values are nanoseconds, exactly what the wall-clock formatter expects.
        const WALL: &WallTime = &WallTime;
        WALL.formatter()
    }
}

/// `criterion_main!` for a benchmark function `bench(c, label)` run twice: with criterion's wall clock and
/// `wall_label`, then with [`OnCpuTime`] and `cpu_label` (what each label means — a name prefix or a group
/// name — is the function's business).
macro_rules! wall_and_cpu_main {
    ($bench:path, $wall_label:expr, $cpu_label:expr) => {
        fn wall_clock(c: &mut ::criterion::Criterion) {
            $bench(c, $wall_label);
        }

        fn on_cpu(c: &mut ::criterion::Criterion<on_cpu::OnCpuTime>) {
            $bench(c, $cpu_label);
        }

        ::criterion::criterion_group!(wall_clock_benches, wall_clock);
        ::criterion::criterion_group! {
            name = on_cpu_benches;
            config = ::criterion::Criterion::default().with_measurement(on_cpu::OnCpuTime);
            targets = on_cpu
        }
        ::criterion::criterion_main!(wall_clock_benches, on_cpu_benches);
    };
}
pub(crate) use wall_and_cpu_main;
