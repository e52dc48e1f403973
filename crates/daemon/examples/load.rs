//! Load measurement of the real daemon process on loopback: CPU share, resident memory, and the latency
//! from a scan's publication to the next `cmd_vel` (the first command computed after the scan arrived:
//! every tick drains all arrivals before deciding, so that command reflects the scan).
//!
//! ```text
//! cargo build --release -p asyncshield-daemon --bin asyncshield --example load
//! target/release/examples/load --seconds 60
//! ```
//! It spawns `asyncshield run` (next to this example's binary, or `--daemon PATH`), connects as a peer
//! and plays a robot: odometry at 50 Hz, scans at 20 Hz, a fresh waypoint packet at 3 Hz.

use asyncshield_testkit::{Port, cdr};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn odom(stamp_ns: i64) -> Vec<u8> {
    cdr::odom(stamp_ns, 0.0, 0.0, 0.0)
}

/// 360 beams, 2.0–3.8 m.
fn scan(stamp_ns: i64) -> Vec<u8> {
    let ranges: Vec<f32> = (0..360).map(|i| 2.0 + (i % 7) as f32 * 0.3).collect();
    cdr::scan(stamp_ns, &ranges)
}

/// 12 poses curving left.
fn path(anchor_ns: i64) -> Vec<u8> {
    let points = (1..=12).map(|i| (0.25 * f64::from(i), 0.02 * f64::from(i * i)));
    cdr::path(anchor_ns, points)
}

/// `(utime + stime)` clock ticks and peak/current RSS in kB of a process, from /proc.
fn proc_stats(pid: u32) -> anyhow::Result<(u64, u64, u64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))?;
    let after_comm = stat
        .rsplit_once(')')
        .map(|(_, rest)| rest)
        .unwrap_or_default();
    let fields: Vec<&str> = after_comm.split_whitespace().collect();
    let ticks = fields[11].parse::<u64>()? + fields[12].parse::<u64>()?;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    let kb = |key: &str| {
        status
            .lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
            .unwrap_or(0)
    };
    Ok((ticks, kb("VmRSS:"), kb("VmHWM:")))
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let seconds: u64 = arg("--seconds").map_or(Ok(30), |s| s.parse())?;
    let daemon = match arg("--daemon") {
        Some(p) => p.into(),
        None => std::env::current_exe()?
            .parent()
            .and_then(|p| p.parent())
            .map(|p| p.join("asyncshield"))
            .unwrap_or_default(),
    };
    let policy = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/lookahead_fixture.onnx"
    );
    // Held until the end: no other socket takes the daemon's port.
    let port = Port::reserve();
    let mut child = std::process::Command::new(&daemon)
        .args([
            "run",
            "--policy",
            policy,
            "--no-multicast-scouting",
            "--listen",
            &port.tcp(),
        ])
        .env("RUST_LOG", "warn")
        .spawn()?;
    let pid = child.id();

    let mut zc = zenoh::Config::default();
    zc.insert_json5("scouting/multicast/enabled", "false")
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    zc.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let session = zenoh::open(zc).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let cmd_times: Arc<Mutex<Vec<Instant>>> = Arc::default();
    let sink = Arc::clone(&cmd_times);
    let _sub = session
        .declare_subscriber("cmd_vel")
        .callback(move |_| sink.lock().unwrap().push(Instant::now()))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let deadline = Instant::now() + Duration::from_secs(20);
    while cmd_times.lock().unwrap().is_empty() {
        anyhow::ensure!(Instant::now() < deadline, "no cmd_vel from the daemon");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let odom_pub = session
        .declare_publisher("odom")
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let scan_pub = session
        .declare_publisher("scan")
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let intent_pub = session
        .declare_publisher("asyncshield/intent")
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;

    let start = Instant::now();
    let robot_ns = |t: Instant| cdr::ROBOT_EPOCH_NS + (t - start).as_nanos() as i64;
    let warmup = Duration::from_secs(3);
    let mut scan_times = Vec::new();
    let mut cpu0 = None;
    // A 10 ms base period: odometry every 2nd step (50 Hz), scans every 5th (20 Hz), packets every 33rd (3 Hz).
    let mut interval = tokio::time::interval(Duration::from_millis(10));
    for i in 0u64.. {
        interval.tick().await;
        let now = Instant::now();
        if now - start > warmup + Duration::from_secs(seconds) {
            break;
        }
        if cpu0.is_none() && now - start > warmup {
            cpu0 = Some((proc_stats(pid)?.0, now));
        }
        if i % 2 == 0 {
            odom_pub
                .put(odom(robot_ns(now)))
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        if i % 5 == 0 {
            let t = Instant::now();
            scan_pub
                .put(scan(robot_ns(t)))
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            if t - start > warmup {
                scan_times.push(t);
            }
        }
        if i % 33 == 0 {
            intent_pub
                .put(path(robot_ns(now) - 400_000_000))
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
    }
    let (ticks1, rss_kb, peak_kb) = proc_stats(pid)?;
    let (ticks0, t0) = cpu0.unwrap_or((0, start));
    let clk_tck = 100.0; // USER_HZ on Linux
    let cpu_share = (ticks1 - ticks0) as f64 / clk_tck / t0.elapsed().as_secs_f64();

    let cmds = cmd_times.lock().unwrap().clone();
    let mut latencies_ms: Vec<f64> = scan_times
        .iter()
        .filter_map(|&s| {
            cmds.iter()
                .find(|&&c| c > s)
                .map(|&c| (c - s).as_secs_f64() * 1e3)
        })
        .collect();
    latencies_ms.sort_by(f64::total_cmp);
    let _ = std::process::Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status();
    let exit = child.wait()?;
    println!(
        "measured {seconds} s after {} s warm-up; daemon exit {exit}",
        warmup.as_secs()
    );
    println!("cpu: {:.2} % of one core", 100.0 * cpu_share);
    println!(
        "rss: {:.1} MB now, {:.1} MB peak",
        rss_kb as f64 / 1024.0,
        peak_kb as f64 / 1024.0
    );
    if latencies_ms.is_empty() {
        anyhow::bail!("no scan→cmd_vel latency samples");
    }
    println!(
        "scan publication -> next cmd_vel, ms (n = {}): min {:.2} p50 {:.2} p90 {:.2} p99 {:.2} max {:.2}",
        latencies_ms.len(),
        latencies_ms[0],
        percentile(&latencies_ms, 0.5),
        percentile(&latencies_ms, 0.9),
        percentile(&latencies_ms, 0.99),
        latencies_ms[latencies_ms.len() - 1]
    );
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}
