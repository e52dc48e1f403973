//! Every CDR decoder (`from_cdr` of each of the 15 ROS 2 message types in `asyncshield_daemon::msg`) on
//! arbitrary bytes. Invariants:
//! - decoding never panics (and never allocates more than the input could hold: libFuzzer's malloc limit);
//! - the size bound is enforced: an accepted payload is refused with `TooLarge` one byte below its length;
//! - whatever decodes re-encodes to a payload that decodes again, to an equal message: bit for bit (the
//!   re-encoding is identical, which covers NaN payloads) and, when the message has no NaN, by `==`.
//!
//! Input: the first byte selects the message type, the rest is the payload.
#![no_main]

use asyncshield_daemon::msg::{self, CdrError, Message};
use libfuzzer_sys::fuzz_target;
use std::fmt::Debug;

const MAX_LEN: usize = 1 << 20;

fn round_trip<M: Message + PartialEq + Debug>(payload: &[u8]) {
    let Ok(m) = M::from_cdr(payload, MAX_LEN) else {
        return;
    };
    // Only a payload of at least the 4-byte header can decode, so `len - 1` does not underflow.
    assert!(
        matches!(
            M::from_cdr(payload, payload.len() - 1),
            Err(CdrError::TooLarge { .. })
        ),
        "a payload above max_len was not refused as too large"
    );
    let bytes = m.to_cdr();
    let again = M::from_cdr(&bytes, bytes.len())
        .unwrap_or_else(|e| panic!("re-encoding of {m:?} does not decode: {e}"));
    assert_eq!(
        again.to_cdr(),
        bytes,
        "re-decoded {again:?} differs from {m:?}"
    );
    #[allow(clippy::eq_op)]
    let nan_free = m == m;
    if nan_free {
        assert_eq!(again, m);
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&selector, payload)) = data.split_first() else {
        return;
    };
    match selector % 15 {
        0 => round_trip::<msg::Time>(payload),
        1 => round_trip::<msg::Header>(payload),
        2 => round_trip::<msg::Point>(payload),
        3 => round_trip::<msg::Quaternion>(payload),
        4 => round_trip::<msg::Pose>(payload),
        5 => round_trip::<msg::PoseStamped>(payload),
        6 => round_trip::<msg::PointStamped>(payload),
        7 => round_trip::<msg::Vector3>(payload),
        8 => round_trip::<msg::Twist>(payload),
        9 => round_trip::<msg::TwistStamped>(payload),
        10 => round_trip::<msg::PoseWithCovariance>(payload),
        11 => round_trip::<msg::TwistWithCovariance>(payload),
        12 => round_trip::<msg::Odometry>(payload),
        13 => round_trip::<msg::Path>(payload),
        _ => round_trip::<msg::LaserScan>(payload),
    }
});
