//! A dev-only `zenoh-bridge-ros2dds`: the published `zenoh-plugin-ros2dds` started as a static plugin of a
//! Zenoh runtime, the way upstream's `zenoh-bridge-ros2dds/src/main.rs` (1.10) does. Only the options the
//! AsyncShield end-to-end test and a robot need: a Zenoh JSON5 config file (`-c`, the `plugins.ros2dds`
//! section included) and upstream's flag names for the rest.

use zenoh::{
    config::Config,
    internal::{plugins::PluginsManager, runtime::RuntimeBuilder},
};
use zenoh_config::ModeDependentValue;
use zenoh_plugin_trait::Plugin;

const USAGE: &str =
    "usage: asyncshield-ros2dds-bridge [-c FILE] [-n NAMESPACE] [-d DOMAIN] [-l ENDPOINT]... \
[-e ENDPOINT]... [-m peer|client|router] [--no-multicast-scouting] [--ros-localhost-only]";

fn fail(message: &str) -> ! {
    eprintln!("asyncshield-ros2dds-bridge: {message}\n{USAGE}");
    std::process::exit(2)
}

fn insert(config: &mut Config, key: &str, json5: &str) {
    if let Err(e) = config.insert_json5(key, json5) {
        fail(&format!("{key} = {json5}: {e}"));
    }
}

fn json_string(s: &str) -> String {
    // Endpoints, namespaces and modes never contain quotes or backslashes; refuse rather than escape.
    if s.contains(['"', '\\']) {
        fail(&format!("unexpected quote in {s:?}"));
    }
    format!("\"{s}\"")
}

fn parse_args() -> Config {
    let mut args = std::env::args().skip(1);
    let mut file = None;
    let mut overrides: Vec<(&str, String)> = Vec::new();
    let (mut listen, mut connect) = (Vec::new(), Vec::new());
    while let Some(arg) = args.next() {
        let mut value = || {
            args.next()
                .unwrap_or_else(|| fail(&format!("{arg} needs a value")))
        };
        match arg.as_str() {
            "-c" | "--config" => file = Some(value()),
            "-n" | "--namespace" => {
                overrides.push(("plugins/ros2dds/namespace", json_string(&value())))
            }
            "-d" | "--domain" => {
                let domain: u32 = value()
                    .parse()
                    .unwrap_or_else(|_| fail("--domain takes an integer"));
                overrides.push(("plugins/ros2dds/domain", domain.to_string()));
            }
            "-m" | "--mode" => overrides.push(("mode", json_string(&value()))),
            "-l" | "--listen" => listen.push(json_string(&value())),
            "-e" | "--connect" => connect.push(json_string(&value())),
            "--no-multicast-scouting" => {
                overrides.push(("scouting/multicast/enabled", "false".into()))
            }
            "--ros-localhost-only" => {
                overrides.push(("plugins/ros2dds/ros_localhost_only", "true".into()))
            }
            "-h" | "--help" => {
                println!("{USAGE}");
                std::process::exit(0)
            }
            other => fail(&format!("unknown argument {other:?}")),
        }
    }
    let mut config = match &file {
        Some(path) => Config::from_file(path).unwrap_or_else(|e| fail(&format!("{path}: {e}"))),
        None => Config::default(),
    };
    // The plugin reads its section from the config: make sure it exists even without a file.
    if config.plugin("ros2dds").is_none() {
        insert(&mut config, "plugins/ros2dds", "{}");
    }
    for (key, value) in overrides {
        insert(&mut config, key, &value);
    }
    if !listen.is_empty() {
        insert(
            &mut config,
            "listen/endpoints",
            &format!("[{}]", listen.join(",")),
        );
    }
    if !connect.is_empty() {
        insert(
            &mut config,
            "connect/endpoints",
            &format!("[{}]", connect.join(",")),
        );
    }
    // As upstream: timestamps on publications (the plugin's PublicationCache for TRANSIENT_LOCAL topics
    // needs them), the admin space on, plugin loading on.
    config
        .timestamping
        .set_enabled(Some(ModeDependentValue::Unique(true)))
        .unwrap();
    config.adminspace.set_enabled(true).unwrap();
    config.plugins_loading.set_enabled(true).unwrap();
    config
}

#[tokio::main]
async fn main() {
    zenoh::init_log_from_env_or("z=info");
    let config = parse_args();
    tracing::info!(
        "asyncshield-ros2dds-bridge: zenoh-plugin-ros2dds {}",
        zenoh_plugin_ros2dds::ROS2Plugin::PLUGIN_LONG_VERSION
    );

    let mut plugins = PluginsManager::static_plugins_only();
    plugins.declare_static_plugin::<zenoh_plugin_ros2dds::ROS2Plugin, &str>("ros2dds", true);
    let mut runtime = match RuntimeBuilder::new(config)
        .plugins_manager(plugins)
        .build()
        .await
    {
        Ok(runtime) => runtime,
        Err(e) => {
            eprintln!("asyncshield-ros2dds-bridge: {e}");
            std::process::exit(1)
        }
    };
    if let Err(e) = runtime.start().await {
        eprintln!("asyncshield-ros2dds-bridge: failed to start the Zenoh runtime: {e}");
        std::process::exit(1)
    }
    // Print once the runtime (and so the plugin) is up: scripts wait for this line.
    println!("ready: zenoh id {}", runtime.zid());
    // SIGTERM/SIGINT end the process; the plugin's DDS participant goes with it.
    let mut term =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).unwrap();
    tokio::select! {
        _ = term.recv() => {}
        _ = tokio::signal::ctrl_c() => {}
    }
}
