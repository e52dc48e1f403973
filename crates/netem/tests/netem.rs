//! Integration tests of asyncshield-netem through its public API.

use asyncshield_netem::{Link, Profile, SendDecision, TraceEntry};

const S: i64 = 1_000_000_000;
const MS: i64 = 1_000_000;

/// The relay test's profile: U(20, 60) ms delay, 20 % Bernoulli loss.
const RELAY_PROFILE: &str = "delay = { kind = \"uniform\", min_s = 0.02, max_s = 0.06 }\n\
                             loss = { kind = \"bernoulli\", probability = 0.2 }";

fn profile(text: &str) -> Profile {
    Profile::parse(text, "test").unwrap_or_else(|e| panic!("{e}"))
}

/// Sends `n` messages (their index) every `step_ns` and returns the trace.
fn run(profile: &Profile, seed: u64, n: usize, step_ns: i64) -> Vec<TraceEntry> {
    let mut link = Link::new(profile, seed).with_trace();
    for i in 0..n {
        let now_ns = i as i64 * step_ns;
        link.send(now_ns, i);
        link.deliver(now_ns).for_each(drop);
    }
    link.trace().to_vec()
}

fn delays_s(trace: &[TraceEntry]) -> Vec<f64> {
    trace
        .iter()
        .filter_map(|e| match e.decision {
            SendDecision::Delivered { arrival_ns } => Some((arrival_ns - e.sent_ns) as f64 * 1e-9),
            _ => None,
        })
        .collect()
}

fn fraction(trace: &[TraceEntry], decision: SendDecision) -> f64 {
    trace.iter().filter(|e| e.decision == decision).count() as f64 / trace.len() as f64
}

/// The empirical `p`-quantile of `values`.
fn quantile(values: &mut [f64], p: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    values[((values.len() - 1) as f64 * p).round() as usize]
}

// Loss, delay and blackout statistics over ≥ 100k packets against the models' closed forms.
mod statistics {
    use super::*;

    /// The virtual-time twin of the relay test (`relay::relayed_samples_meet_their_links_fate_and_keep_their_bytes`),
    /// which checks each relayed sample against this link's decision instead of wall-clock quantiles.
    #[test]
    fn uniform_delay_and_bernoulli_loss_match_the_closed_form() {
        let n = 100_000;
        let trace = run(&profile(RELAY_PROFILE), 42, n, 4 * MS);
        let lost = fraction(&trace, SendDecision::DroppedByLoss);
        assert!(
            (lost - 0.2).abs() < 4.0 * (0.2 * 0.8 / n as f64).sqrt(),
            "loss {lost}"
        );
        let mut delays = delays_s(&trace);
        assert!(delays.iter().all(|d| (0.02..=0.06).contains(d)));
        for p in [0.1, 0.5, 0.9] {
            let got = quantile(&mut delays, p);
            let expected = 0.02 + p * 0.04;
            assert!(
                (got - expected).abs() < 5e-4,
                "p{p}: {got} s vs {expected} s"
            );
        }
    }

    #[test]
    fn bernoulli_loss_is_within_three_sigma() {
        let p = 0.15;
        let n = 200_000;
        let trace = run(
            &profile(
                "delay = { kind = \"constant\", value_s = 0 }\n\
                                  loss = { kind = \"bernoulli\", probability = 0.15 }",
            ),
            11,
            n,
            MS,
        );
        let lost = fraction(&trace, SendDecision::DroppedByLoss);
        let sigma = (p * (1.0 - p) / n as f64).sqrt();
        assert!(
            (lost - p).abs() < 3.0 * sigma,
            "lost {lost}, expected {p} ± {}",
            3.0 * sigma
        );
    }

    #[test]
    fn mixed_delay_quantiles_match_the_paper_mixture() {
        let mixed = Profile::preset("mixed").unwrap();
        let model = mixed.fixed().unwrap();
        let trace = run(&mixed, 12, 150_000, 10 * MS);
        let mut delays = delays_s(&trace);
        assert!(delays.len() > 100_000, "{} delivered", delays.len());
        // Each empirical quantile must sit between the exact quantiles half a percent either side.
        for p in [0.05, 0.25, 0.5, 0.75, 0.89, 0.92, 0.95, 0.99] {
            let got = quantile(&mut delays, p);
            let (lo, hi) = (
                model.delay.quantile(p - 0.005),
                model.delay.quantile(p + 0.005),
            );
            assert!(lo <= got && got <= hi, "p{p}: {got} not in [{lo}, {hi}]");
        }
        // Spikes (q = 0.1) and the mean 0.9·0.2 + 0.1·1.0 = 0.28 s.
        let n = delays.len() as f64;
        let spikes = delays.iter().filter(|&&d| d >= 0.5).count() as f64 / n;
        assert!(
            (spikes - 0.1).abs() < 3.0 * (0.09 / n).sqrt(),
            "spike fraction {spikes}"
        );
        let mean = delays.iter().sum::<f64>() / n;
        assert!((mean - 0.28).abs() < 0.003, "mean delay {mean}");
        assert!(
            delays
                .iter()
                .all(|&d| (0.15..=0.25).contains(&d) || (0.5..=1.5).contains(&d))
        );
    }

    #[test]
    fn truncated_normal_and_pareto_delays_have_their_means() {
        for (text, tolerance) in [
            (
                "delay = { kind = \"normal\", mean_s = 0.1, std_s = 0.1 }",
                0.002,
            ),
            (
                "delay = { kind = \"pareto\", min_s = 0.1, shape = 2.5 }",
                0.004,
            ),
            (
                "delay = { kind = \"pareto\", min_s = 0.1, shape = 0.8, max_s = 3.0 }",
                0.01,
            ),
        ] {
            let p = profile(text);
            let expected = p.fixed().unwrap().delay.mean_s();
            let delays = delays_s(&run(&p, 13, 200_000, MS));
            assert!(delays.iter().all(|&d| d >= 0.0));
            let mean = delays.iter().sum::<f64>() / delays.len() as f64;
            assert!(
                (mean - expected).abs() < tolerance,
                "{text}: mean {mean} vs {expected}"
            );
        }
    }

    #[test]
    fn delay_correlation_correlates_successive_packets() {
        let lag1 = |rho: f64| {
            let p = profile(&format!(
                "delay = {{ kind = \"uniform\", min_s = 0.1, max_s = 0.3 }}\ndelay_correlation = {rho}"
            ));
            let d = delays_s(&run(&p, 14, 100_000, MS));
            let mean = d.iter().sum::<f64>() / d.len() as f64;
            let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>();
            d.windows(2)
                .map(|w| (w[0] - mean) * (w[1] - mean))
                .sum::<f64>()
                / var
        };
        // The AR(1) update u' = (1 − ρ)·fresh + ρ·u has lag-1 autocorrelation ρ.
        assert!(lag1(0.0).abs() < 0.01);
        assert!((lag1(0.75) - 0.75).abs() < 0.01, "{}", lag1(0.75));
    }

    #[test]
    fn gilbert_elliott_loss_is_stationary_and_bursty() {
        let (p_gb, p_bg, loss_good, loss_bad) = (0.05, 0.3, 0.01, 0.8);
        let p = profile(&format!(
            "delay = {{ kind = \"constant\", value_s = 0 }}\nloss = {{ kind = \"gilbert_elliott\", \
             p_good_to_bad = {p_gb}, p_bad_to_good = {p_bg}, loss_in_good = {loss_good}, loss_in_bad = {loss_bad} }}"
        ));
        let expected = (p_bg * loss_good + p_gb * loss_bad) / (p_gb + p_bg);
        assert!((p.fixed().unwrap().loss.stationary_loss() - expected).abs() < 1e-15);
        let trace = run(&p, 15, 500_000, MS);
        let lost: Vec<bool> = trace
            .iter()
            .map(|e| e.decision == SendDecision::DroppedByLoss)
            .collect();
        let rate = lost.iter().filter(|&&l| l).count() as f64 / lost.len() as f64;
        // The chain's autocorrelation widens the error of the mean to ≈ 0.001 here; 0.004 is > 3σ.
        assert!(
            (rate - expected).abs() < 0.004,
            "loss {rate} vs stationary {expected}"
        );
        let after_loss = lost.windows(2).filter(|w| w[0]).count() as f64;
        let loss_after_loss = lost.windows(2).filter(|w| w[0] && w[1]).count() as f64 / after_loss;
        assert!(
            loss_after_loss > 3.0 * rate,
            "bursty: P(loss | loss) = {loss_after_loss}, rate {rate}"
        );
    }

    #[test]
    fn blackouts_cover_r_out_of_time_with_outages_in_range() {
        let mixed = Profile::preset("mixed").unwrap();
        let link: Link<()> = Link::new(&mixed, 16);
        let horizon_ns = 1_000_000 * S;
        let outages = link.blackouts().unwrap().outages_between(0, horizon_ns);
        let covered: i64 = outages
            .iter()
            .map(|&(s, e)| e.min(horizon_ns) - s.max(0))
            .sum();
        let fraction = covered as f64 / horizon_ns as f64;
        assert!(
            (fraction - 0.05).abs() < 0.0025,
            "outage fraction {fraction} over {} outages",
            outages.len()
        );
        let inner = &outages[1..outages.len() - 1];
        assert!(
            inner.iter().all(|&(s, e)| (S..=2 * S).contains(&(e - s))),
            "durations inside U(1, 2) s"
        );
        let mean_s = inner
            .iter()
            .map(|&(s, e)| (e - s) as f64 * 1e-9)
            .sum::<f64>()
            / inner.len() as f64;
        assert!((mean_s - 1.5).abs() < 0.01, "mean outage {mean_s} s");
        let gaps: Vec<f64> = inner
            .windows(2)
            .map(|w| (w[1].0 - w[0].1) as f64 * 1e-9)
            .collect();
        let mean_up_s = gaps.iter().sum::<f64>() / gaps.len() as f64;
        assert!((mean_up_s - 28.5).abs() < 0.6, "mean up time {mean_up_s} s");
    }

    #[test]
    fn packets_sent_in_a_blackout_are_all_dropped() {
        let mixed = Profile::preset("mixed").unwrap();
        let trace = run(&mixed, 17, 200_000, 50 * MS);
        let link: Link<()> = Link::new(&mixed, 17);
        let outages = link
            .blackouts()
            .unwrap()
            .outages_between(0, 200_000 * 50 * MS);
        let in_outage = |t: i64| outages.iter().any(|&(s, e)| s <= t && t < e);
        for e in &trace {
            assert_eq!(
                e.decision == SendDecision::DroppedByBlackout,
                in_outage(e.sent_ns),
                "at {}",
                e.sent_ns
            );
        }
        // 10 000 s ≈ 333 cycles: the packet-level fraction is within 4σ ≈ 0.012 of r_out.
        let blacked_out = fraction(&trace, SendDecision::DroppedByBlackout);
        assert!((blacked_out - 0.05).abs() < 0.012, "{blacked_out}");
        // Random loss applies to the rest: 0.15 of the packets outside outages.
        let lost = fraction(&trace, SendDecision::DroppedByLoss) / (1.0 - blacked_out);
        assert!((lost - 0.15).abs() < 0.004, "{lost}");
    }
}

// Same seed, same trace; the trace is a pure function of the seed, not of the platform or the send pattern.
mod determinism {
    use super::*;

    #[test]
    fn same_seed_gives_identical_traces_and_different_seeds_differ() {
        let mixed = Profile::preset("mixed").unwrap();
        let a = run(&mixed, 21, 100_000, 10 * MS);
        assert_eq!(a, run(&mixed, 21, 100_000, 10 * MS));
        assert_ne!(a, run(&mixed, 22, 100_000, 10 * MS));
        let train = Profile::preset("train").unwrap();
        assert_eq!(train.episode(5), train.episode(5));
        assert_ne!(train.episode(5), train.episode(6));
    }

    #[test]
    fn trace_digest_is_pinned() {
        // FNV-1a over the first 10k decisions of `mixed`, seed 1. A change here changes every recorded
        // experiment: only update it deliberately (new model semantics), never to make a test pass.
        let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
        for e in run(&Profile::preset("mixed").unwrap(), 1, 10_000, 10 * MS) {
            let code = match e.decision {
                SendDecision::Delivered { arrival_ns } => arrival_ns,
                SendDecision::DroppedByLoss => -1,
                SendDecision::DroppedByBlackout => -2,
                SendDecision::DroppedByOverflow => -3,
            };
            for byte in e
                .sent_ns
                .to_le_bytes()
                .into_iter()
                .chain(code.to_le_bytes())
            {
                hash = (hash ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
        assert_eq!(hash, PINNED_MIXED_DIGEST, "{hash:#x}");
    }

    const PINNED_MIXED_DIGEST: u64 = 0x2436_18e3_f6a9_c97f;

    #[test]
    fn blackouts_do_not_depend_on_how_often_packets_are_sent() {
        let mixed = Profile::preset("mixed").unwrap();
        let dense = run(&mixed, 23, 74_000, 10 * MS);
        let sparse = run(&mixed, 23, 2_000, 370 * MS);
        let dense_at =
            |t: i64| dense[(t / (10 * MS)) as usize].decision == SendDecision::DroppedByBlackout;
        assert!(
            sparse
                .iter()
                .any(|e| e.decision == SendDecision::DroppedByBlackout)
        );
        for e in &sparse {
            assert_eq!(
                e.decision == SendDecision::DroppedByBlackout,
                dense_at(e.sent_ns),
                "at {}",
                e.sent_ns
            );
        }
    }

    #[test]
    fn loss_changes_leave_the_delays_of_survivors_unchanged() {
        let lossy = Profile::preset("mixed").unwrap();
        let mut lossless = lossy.clone();
        lossless.loss = asyncshield_netem::Loss::None;
        lossless.blackout = None;
        let a = run(&lossy, 24, 10_000, 10 * MS);
        let b = run(&lossless, 24, 10_000, 10 * MS);
        for (x, y) in a.iter().zip(&b) {
            if let SendDecision::Delivered { .. } = x.decision {
                assert_eq!(x.decision, y.decision);
            }
        }
    }
}

// Delivery is by arrival time; a zero-delay, zero-loss link is a transparent pipe.
mod ordering {
    use super::*;

    #[test]
    fn delivery_is_in_arrival_order_and_reorders_sends() {
        let mut link = Link::new(&Profile::preset("jitter").unwrap(), 31);
        let mut arrival = Vec::new();
        let mut delivered = Vec::new();
        let mut last_check_ns = 0;
        for i in 0..20_000usize {
            let now_ns = i as i64 * MS;
            match link.send(now_ns, i) {
                SendDecision::Delivered { arrival_ns } => arrival.push(arrival_ns),
                other => panic!("jitter has no loss: {other:?}"),
            }
            if i % 10 == 0 {
                for m in link.deliver(now_ns) {
                    assert!(
                        last_check_ns < arrival[m] && arrival[m] <= now_ns,
                        "delivered when due"
                    );
                    delivered.push(m);
                }
                last_check_ns = now_ns;
            }
        }
        let next_arrival_ns = link.next_arrival_ns();
        let first_left = link.deliver(i64::MAX).next();
        assert_eq!(next_arrival_ns, first_left.map(|m| arrival[m]));
        delivered.extend(first_left);
        delivered.extend(link.deliver(i64::MAX));
        assert_eq!(delivered.len(), 20_000);
        assert!(
            delivered.windows(2).all(|w| arrival[w[0]] <= arrival[w[1]]),
            "arrival order"
        );
        assert!(
            delivered.windows(2).any(|w| w[0] > w[1]),
            "differing delays reorder sends"
        );
        assert_eq!(link.stats().delivered, 20_000);
        assert_eq!(link.in_flight(), 0);
    }

    #[test]
    fn zero_delay_zero_loss_is_a_transparent_pipe() {
        let mut link = Link::new(&profile("delay = { kind = \"constant\", value_s = 0 }"), 32);
        for i in 0..100_000u32 {
            let now_ns = i64::from(i) * 3 * MS;
            assert_eq!(
                link.send(now_ns, i),
                SendDecision::Delivered { arrival_ns: now_ns }
            );
            assert_eq!(link.deliver(now_ns).collect::<Vec<_>>(), [i]);
        }
        let stats = link.stats();
        assert_eq!((stats.sent, stats.delivered), (100_000, 100_000));
    }

    #[test]
    fn equal_arrivals_keep_send_order() {
        let mut link = Link::new(&Profile::preset("ideal").unwrap(), 33);
        for i in 0..1000 {
            link.send(0, i);
        }
        assert_eq!(
            link.deliver(200 * MS).collect::<Vec<_>>(),
            (0..1000).collect::<Vec<_>>()
        );
    }

    #[test]
    fn send_with_makes_only_delivered_messages_and_decides_like_send() {
        // A lossy, blacked-out, capped link, so every fate occurs.
        let train = Profile::preset("train").unwrap();
        let (mut plain, mut lazy) = (
            Link::new(&train, 8).with_queue_limit(4).with_trace(),
            Link::new(&train, 8).with_queue_limit(4).with_trace(),
        );
        let mut made = Vec::new();
        let (mut delivered_plain, mut delivered_lazy) = (Vec::new(), Vec::new());
        for i in 0..20_000 {
            let now_ns = i * 100 * MS;
            let decision = lazy.send_with(now_ns, || {
                made.push(i);
                i
            });
            assert_eq!(plain.send(now_ns, i), decision, "message {i}");
            assert_eq!(
                made.last() == Some(&i),
                matches!(decision, SendDecision::Delivered { .. }),
                "message {i} made exactly when delivered"
            );
            delivered_plain.extend(plain.deliver(now_ns));
            delivered_lazy.extend(lazy.deliver(now_ns));
        }
        assert_eq!(plain.trace(), lazy.trace());
        assert_eq!(delivered_plain, delivered_lazy);
        let stats = lazy.stats();
        assert!(
            stats.dropped_by_loss > 0
                && stats.dropped_by_blackout > 0
                && stats.dropped_by_overflow > 0,
            "every fate exercised: {stats:?}"
        );
        assert_eq!(
            made.len() as u64,
            stats.sent
                - stats.dropped_by_loss
                - stats.dropped_by_blackout
                - stats.dropped_by_overflow
        );
    }

    #[test]
    fn a_full_queue_drops_new_messages() {
        let mut link = Link::new(&Profile::preset("ideal").unwrap(), 34).with_queue_limit(3);
        let decisions: Vec<_> = (0..5).map(|i| link.send(i, i)).collect();
        assert_eq!(decisions[3], SendDecision::DroppedByOverflow);
        assert_eq!(decisions[4], SendDecision::DroppedByOverflow);
        assert_eq!(link.deliver(S).collect::<Vec<_>>(), [0, 1, 2]);
        assert_eq!(link.stats().dropped_by_overflow, 2);
        assert!(
            matches!(link.send(S, 9), SendDecision::Delivered { .. }),
            "room again after delivery"
        );
    }
}

// The real-time relay between two real Zenoh sessions on loopback (multicast scouting off, explicit TCP
// endpoint on a reserved port): each sample meets the fate the seeded link gives it (the same `Link` the
// virtual-time tests above prove), never early; bytes are unchanged.
#[cfg(feature = "relay")]
mod relay {
    use std::collections::HashMap;
    use std::sync::mpsc;
    use std::time::{Duration, Instant};

    use asyncshield_netem::relay::{RelayConfig, run};
    use asyncshield_netem::{Link, SendDecision};
    use asyncshield_testkit::Port;
    use rand::{RngExt, SeedableRng};
    use zenoh::bytes::Encoding;

    const MEASURED: u32 = 500;
    const PERIOD: Duration = Duration::from_millis(4);
    const LOSS: f64 = 0.2;

    fn loopback_config(endpoint_key: &str, endpoint: &str) -> zenoh::Config {
        let mut config = zenoh::Config::default();
        config.insert_json5("mode", "\"peer\"").unwrap();
        config
            .insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        config
            .insert_json5(endpoint_key, &format!("[\"{endpoint}\"]"))
            .unwrap();
        config
    }

    /// How late a relayed sample may be on top of its delay: what a loaded 2-core machine keeps. A relay that
    /// held samples for its stats period (500 ms here) or by a wrong unit still fails the median check.
    const LATE_MAX: Duration = Duration::from_secs(1);
    const LATE_MEDIAN_MAX: Duration = Duration::from_millis(100);

    /// Payload: a phase byte (0 warm-up, 1 measured), the sequence number, then random bytes.
    fn payload(phase: u8, seq: u32, rng: &mut impl RngExt) -> Vec<u8> {
        let mut bytes = vec![phase];
        bytes.extend_from_slice(&seq.to_le_bytes());
        bytes.extend((0..64 + seq % 200).map(|_| rng.random::<u8>()));
        bytes
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn relayed_samples_meet_their_links_fate_and_keep_their_bytes() {
        tokio::time::timeout(Duration::from_secs(30), relay_round_trip())
            .await
            .expect("relay test timed out");
    }

    async fn relay_round_trip() {
        let port = Port::reserve();
        let endpoint = port.tcp();
        let profile = super::profile(super::RELAY_PROFILE);
        let mut config = RelayConfig::new(
            "test/cloud/intent",
            "test/robot/intent",
            profile.clone(),
            loopback_config("listen/endpoints", &endpoint),
        );
        config.seed = 42;
        config.stats_interval = Duration::from_millis(500);
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let relay = tokio::spawn(run(config, async move {
            let _ = stopped.await;
        }));

        let session = zenoh::open(loopback_config("connect/endpoints", &endpoint))
            .await
            .unwrap();
        let (tx, rx) = mpsc::channel::<(Instant, Vec<u8>, Option<Vec<u8>>, Encoding)>();
        let _subscriber = session
            .declare_subscriber("test/robot/intent")
            .callback(move |sample| {
                let attachment = sample.attachment().map(|a| a.to_bytes().into_owned());
                let _ = tx.send((
                    Instant::now(),
                    sample.payload().to_bytes().into_owned(),
                    attachment,
                    sample.encoding().clone(),
                ));
            })
            .await
            .unwrap();
        let publisher = session
            .declare_publisher("test/cloud/intent")
            .await
            .unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);

        // Warm up until the relay's subscriber and our subscriber are both routed (bounded: 10 s).
        let mut warm_ups = 0u32;
        let warm_deadline = Instant::now() + Duration::from_secs(10);
        'warm: loop {
            assert!(
                Instant::now() < warm_deadline,
                "no sample came through the relay"
            );
            publisher.put(payload(0, warm_ups, &mut rng)).await.unwrap();
            warm_ups += 1;
            tokio::time::sleep(Duration::from_millis(20)).await;
            while let Ok((_, bytes, _, _)) = rx.try_recv() {
                if bytes[0] == 0 {
                    break 'warm;
                }
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
        while rx.try_recv().is_ok() {}

        let mut sent = HashMap::new();
        let start = Instant::now();
        for seq in 0..MEASURED {
            tokio::time::sleep_until((start + PERIOD * seq).into()).await;
            let bytes = payload(1, seq, &mut rng);
            let attachment = seq.to_be_bytes().repeat(3);
            let sent_at = Instant::now();
            publisher
                .put(bytes.clone())
                .encoding(Encoding::APPLICATION_OCTET_STREAM)
                .attachment(attachment.clone())
                .await
                .unwrap();
            sent.insert(seq, (sent_at, bytes, attachment));
        }

        // The relay's fates, in virtual time: its link with the same profile and seed, fed the same samples in
        // the same order (the warm-ups first). Uniform delay and Bernoulli loss draw the same numbers whatever
        // the send times, so every sample's fate and delay are known exactly.
        let mut twin: Link<()> = Link::new(&profile, 42);
        for _ in 0..warm_ups {
            twin.send(0, ());
        }
        let expected: HashMap<u32, Duration> = (0..MEASURED)
            .filter_map(|seq| match twin.send(0, ()) {
                SendDecision::Delivered { arrival_ns } => {
                    Some((seq, Duration::from_nanos(arrival_ns as u64)))
                }
                _ => None,
            })
            .collect();

        // Wait (bounded) for every sample the twin delivers, however loaded the machine, then stop.
        let mut received = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut measured = 0;
        while measured < expected.len() && Instant::now() < deadline {
            match rx.try_recv() {
                Ok(r) => {
                    measured += usize::from(r.1[0] == 1);
                    received.push(r);
                }
                Err(_) => tokio::time::sleep(Duration::from_millis(10)).await,
            }
        }
        // Anything the relay would still (wrongly) send.
        tokio::time::sleep(Duration::from_millis(100)).await;
        stop.send(()).unwrap();
        let stats = relay.await.unwrap().unwrap();
        received.extend(rx.try_iter());
        // The relay saw every sample (reliable loopback TCP), in order: the twin's fates are its fates.
        assert_eq!(stats.sent, u64::from(warm_ups + MEASURED), "{stats:?}");

        let mut delays_ms = Vec::new();
        let mut late = Vec::new();
        let mut seen = std::collections::HashSet::new();
        for (at, bytes, attachment, encoding) in received {
            if bytes[0] != 1 {
                continue;
            }
            let seq = u32::from_le_bytes(bytes[1..5].try_into().unwrap());
            assert!(seen.insert(seq), "sample {seq} relayed twice");
            let delay = *expected
                .get(&seq)
                .unwrap_or_else(|| panic!("sample {seq} relayed, but its link drops it"));
            let (sent_at, sent_bytes, sent_attachment) = &sent[&seq];
            assert_eq!(&bytes, sent_bytes, "payload of {seq} changed");
            assert_eq!(
                attachment.as_ref(),
                Some(sent_attachment),
                "attachment of {seq} changed"
            );
            assert_eq!(encoding, Encoding::APPLICATION_OCTET_STREAM);
            let took = at.duration_since(*sent_at);
            // Never early: the relay sends at its arrival, and it received the sample after we sent it.
            assert!(
                took >= delay,
                "sample {seq} after {took:?}, its delay {delay:?}"
            );
            assert!(
                took - delay <= LATE_MAX,
                "sample {seq} after {took:?}, its delay {delay:?}"
            );
            late.push(took - delay);
            delays_ms.push(took.as_secs_f64() * 1e3);
        }
        assert_eq!(
            seen.len(),
            expected.len(),
            "relayed {} of the {} samples its link delivers",
            seen.len(),
            expected.len()
        );
        late.sort();
        let late_median = late[late.len() / 2];
        assert!(
            late_median <= LATE_MEDIAN_MAX,
            "median lateness {late_median:?}"
        );

        // It accounted for each one.
        assert_eq!(
            stats.sent,
            stats.delivered + stats.dropped_by_loss,
            "{stats:?}"
        );
        let relayed_warm_ups = stats.delivered - delays_ms.len() as u64;
        assert!(
            relayed_warm_ups <= u64::from(warm_ups),
            "every measured sample we got was counted: {stats:?}"
        );

        // Loss: within 4σ of the profile.
        let n = f64::from(MEASURED);
        let loss = 1.0 - delays_ms.len() as f64 / n;
        assert!(
            (loss - LOSS).abs() < 4.0 * (LOSS * (1.0 - LOSS) / n).sqrt(),
            "relayed loss {loss}"
        );

        // The delays' distribution is the profile's: proven in virtual time by
        // `statistics::uniform_delay_and_bernoulli_loss_match_the_closed_form` on this very profile.
        delays_ms.sort_by(f64::total_cmp);
        eprintln!(
            "relay: {} of {MEASURED} relayed, p10/p50/p90 = {:.2}/{:.2}/{:.2} ms, max {:.2} ms, median {late_median:?} late",
            delays_ms.len(),
            delays_ms[delays_ms.len() / 10],
            delays_ms[delays_ms.len() / 2],
            delays_ms[delays_ms.len() * 9 / 10],
            delays_ms[delays_ms.len() - 1]
        );
        session.close().await.unwrap();
    }
}
