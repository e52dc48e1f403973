//! The simulated cloud VLA as a Zenoh node: publishes each plan the emulator made as a `nav_msgs/Path` whose
//! stamp echoes `t_a`, after its thinking time. Its key is the netem relay's input, so the robot only ever
//! sees what the degraded link lets through.

use std::time::Duration;

use asyncshield_daemon::msg::Message;
use asyncshield_sim::vla::WaypointPacket;
use tokio::sync::mpsc;

use super::{LiveError, wire, zenoh_error};

/// Publishes every packet from `plans` on `key` after `think` (in order), until the channel closes.
/// Returns how many were published.
///
/// # Errors
/// [`LiveError`] when the key cannot be declared or an anchor does not fit a ROS time.
pub async fn run(
    session: &zenoh::Session,
    key: &str,
    mut plans: mpsc::UnboundedReceiver<WaypointPacket>,
    think: Duration,
) -> Result<u64, LiveError> {
    let publisher = session
        .declare_publisher(key.to_owned())
        .await
        .map_err(zenoh_error("declaring the cloud intent"))?;
    let mut sent = 0;
    while let Some(packet) = plans.recv().await {
        if !think.is_zero() {
            tokio::time::sleep(think).await;
        }
        let path = wire::path(&packet, packet.anchor)?;
        if let Err(e) = publisher.put(path.to_cdr()).await {
            tracing::warn!(cause = %e, "cloud publish failed");
        }
        sent += 1;
    }
    Ok(sent)
}
