//! `asyncshield-sim`: run simulated episodes of a scenario with one method, and look at them.
//!
//! ```text
//! asyncshield-sim run --scenario paper-eval-mixed --seed 7 --method reprojection --plot ep7.png --mcap ep7.mcap
//! asyncshield-sim run --scenario my.toml --seed 0 --episodes 100 --method naive
//! asyncshield-sim run --scenario paper-eval-mixed --seed 7 --method asyncshield --plot ep7-full.png
//! asyncshield-sim scenarios
//! asyncshield-sim eval --scenario paper-eval-ideal paper-eval-mixed --methods all --episodes 600 --seed 0 --out results
//! ```
//!
//! Exit codes: 0 success, 1 runtime failure (e.g. an unwritable output), 2 bad arguments or configuration.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use asyncshield_core::metrics::{EpisodeSummary, Outcome, aggregate};
use asyncshield_sim::baselines::{MethodId, Models, Runner};
use asyncshield_sim::mcap_export::write_mcap_file;
use asyncshield_sim::plot::write_figure;
use asyncshield_sim::scenario::Scenario;
use asyncshield_sim::trace::record_episode;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Parser)]
#[command(
    name = "asyncshield-sim",
    version,
    about = "Deterministic AsyncShield simulator episodes"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run episodes `seed, seed+1, …` of a scenario with one method and print the metrics.
    Run(RunArgs),
    /// List the shipped scenario presets.
    Scenarios,
    /// Reproduce the paper's Tables I–III and Fig. 3: every method on the same episodes (crates/sim/README.md).
    Eval(EvalArgs),
}

#[derive(clap::Args)]
struct EvalArgs {
    /// Scenarios (preset names or TOML paths). The paper's Doggo / Racecar presets form Table III.
    #[arg(long, num_args = 1.., default_values = ["paper-eval-ideal", "paper-eval-mixed", "paper-eval-doggo-a",
        "paper-eval-doggo-b", "paper-eval-racecar-a", "paper-eval-racecar-b"])]
    scenario: Vec<String>,
    /// Override a scenario key for every scenario, `dotted.key=value` with a TOML value (repeatable), e.g.
    /// `--set world.dynamic_yield_to_robot=false`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Comma-separated methods, or `all` (see README for the names).
    #[arg(long, default_value = "all", value_delimiter = ',')]
    methods: Vec<String>,
    /// Episodes per method and scenario (default: the scenario's `seeds.episodes`, 600 for the presets).
    #[arg(long)]
    episodes: Option<u64>,
    /// Seed of episode 0 (default: the scenario's `seeds.first`, or `seeds.validation_first` with
    /// `--validation`).
    #[arg(long)]
    seed: Option<u64>,
    /// Run the validation seeds (`seeds.validation_first`, 10000 for the presets), where everything that is
    /// tuned or selected is tuned or selected; the evaluation seeds are for the reported tables only.
    #[arg(long)]
    validation: bool,
    /// Output folder for the tables, JSON, CSV, fig3.png and fig3/*.mcap.
    #[arg(long)]
    out: PathBuf,
    /// Worker threads (default: one per core); results do not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    #[command(flatten)]
    models: ModelArgs,
    /// Skip Fig. 3 and its MCAP files.
    #[arg(long)]
    no_figure: bool,
}

#[derive(clap::Args)]
struct RunArgs {
    /// Preset name (see `scenarios`) or path to a scenario TOML file.
    #[arg(long)]
    scenario: String,
    /// Seed of the first episode (default: the scenario's `seeds.first`).
    #[arg(long)]
    seed: Option<u64>,
    /// Method, any that `eval` runs: asyncshield, a2c2, rtc, naive, no-temporal-alignment, no-rl-adapter,
    /// no-safety, asyncshield-governor, reprojection, oracle, blind-fresh.
    #[arg(long, default_value = "reprojection")]
    method: MethodId,
    /// Number of consecutive episodes.
    #[arg(long, default_value_t = 1)]
    episodes: u64,
    /// Trajectory figure (.png or .svg). With several episodes `{seed}` in the name is replaced, or
    /// `-seed<N>` is appended before the extension.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// MCAP file for Foxglove, named like `--plot`.
    #[arg(long)]
    mcap: Option<PathBuf>,
    #[command(flatten)]
    models: ModelArgs,
}

/// The model files of the learned methods.
#[derive(clap::Args)]
struct ModelArgs {
    /// AsyncShield model (default: models/asyncshield.onnx of this checkout).
    #[arg(long)]
    model: Option<PathBuf>,
    /// λ = 0 model of the w/o-safety ablation (default: models/asyncshield-nosafety.onnx).
    #[arg(long)]
    model_nosafety: Option<PathBuf>,
    /// A2C2 residual head (default: models/a2c2-head.onnx).
    #[arg(long)]
    a2c2_head: Option<PathBuf>,
}

impl ModelArgs {
    fn models(&self) -> Models {
        let defaults = Models::default();
        Models {
            asyncshield: self.model.clone().unwrap_or(defaults.asyncshield),
            no_safety: self.model_nosafety.clone().unwrap_or(defaults.no_safety),
            a2c2_head: self.a2c2_head.clone().unwrap_or(defaults.a2c2_head),
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Scenarios => {
            for name in Scenario::preset_names() {
                let scenario = Scenario::preset(name).expect("shipped presets are valid (tested)");
                println!("{name:24} {}", scenario.description);
            }
            ExitCode::SUCCESS
        }
        Command::Eval(args) => match eval(args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::from(if e.is::<asyncshield_sim::eval::EvalError>() {
                    2
                } else {
                    1
                })
            }
        },
        Command::Run(args) => {
            let scenario = match Scenario::load(&args.scenario) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            match run(&scenario, &args) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e:#}");
                    // A model that is missing or refused is a bad argument, like an unknown scenario.
                    ExitCode::from(if e.is::<asyncshield_sim::baselines::Unavailable>() {
                        2
                    } else {
                        1
                    })
                }
            }
        }
    }
}

fn run(scenario: &Scenario, args: &RunArgs) -> anyhow::Result<()> {
    let first = args.seed.unwrap_or(scenario.seeds.first);
    let progress = if args.episodes > 1 {
        let bar = ProgressBar::new(args.episodes);
        bar.set_style(
            ProgressStyle::with_template(
                "{bar:40} {pos}/{len} episodes  {per_sec}  eta {eta}  {msg}",
            )
            .expect("static template"),
        );
        bar
    } else {
        ProgressBar::hidden()
    };
    // Output folders are created, so `--plot out/ep.png` works on a fresh checkout.
    for template in args.plot.iter().chain(&args.mcap) {
        if let Some(dir) = template.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
    }
    let models = args.models.models();
    let mut summaries: Vec<EpisodeSummary> = Vec::new();
    for seed in first..first + args.episodes {
        // A fresh instance per episode, as `eval` builds them.
        let mut runner = args.method.build(&models)?;
        let summary = if args.plot.is_some() || args.mcap.is_some() {
            let Runner::Method(method) = &mut runner else {
                anyhow::bail!(
                    "{} drives the actuator from the ground truth and records no trace: run it without --plot / --mcap",
                    args.method.label()
                );
            };
            let trace = record_episode(&args.method.scenario_for(scenario), seed, method.as_mut())
                .with_context(|| format!("episode {seed}"))?;
            if let Some(template) = &args.plot {
                let path = output_path(template, seed, args.episodes);
                write_figure(&trace, &path)?;
            }
            if let Some(template) = &args.mcap {
                let path = output_path(template, seed, args.episodes);
                write_mcap_file(&trace, &scenario.to_json(), &path)?;
            }
            trace.summary
        } else {
            args.method
                .run_episode(&mut runner, scenario, seed)
                .with_context(|| format!("episode {seed}"))?
        };
        summaries.push(summary);
        let successes = summaries
            .iter()
            .filter(|s| s.outcome == Outcome::Success)
            .count();
        progress.set_message(format!(
            "SR {:.1} %",
            100.0 * successes as f64 / summaries.len() as f64
        ));
        progress.inc(1);
    }
    progress.finish_and_clear();
    if args.episodes == 1 {
        let s = &summaries[0];
        println!(
            "{} seed {} {}: {:?} after {:.2} s, {} steps, mean CTE {:.3} m, {} risk steps",
            scenario.name,
            s.episode,
            args.method,
            s.outcome,
            s.duration_s,
            s.steps,
            s.mean_cte_m,
            s.risk_steps
        );
    } else {
        let m = aggregate(&[&summaries])[0];
        let ttg = m.ttg_s.map_or("-".to_owned(), |t| format!("{t:.2} s"));
        println!(
            "{} seeds {}..{} {}: SR {:.1} %  CTE {:.3} m  RER {:.2} %  TTG {} (over its {} successes)",
            scenario.name,
            first,
            first + args.episodes - 1,
            args.method,
            m.success_rate_pct,
            m.cte_m,
            m.rer_pct,
            ttg,
            m.shared_successes
        );
    }
    Ok(())
}

fn eval(args: EvalArgs) -> anyhow::Result<()> {
    use asyncshield_sim::eval::{EvalConfig, EvalError, Progress, evaluate};
    let methods = if args.methods.iter().any(|m| m == "all") {
        MethodId::ALL.to_vec()
    } else {
        args.methods
            .iter()
            .map(|m| m.parse::<MethodId>())
            .collect::<Result<_, _>>()
            .map_err(EvalError::from)?
    };
    let models = args.models.models();
    let config = EvalConfig {
        scenarios: args.scenario,
        overrides: args.overrides,
        methods,
        episodes: args.episodes,
        seed: args.seed,
        validation: args.validation,
        models,
        threads: args.threads,
    };
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} episodes  {per_sec}  eta {eta}")
            .expect("static template"),
    );
    let started = std::time::Instant::now();
    let evaluation = evaluate(&config, &|p| match p {
        Progress::Planned { episodes } => bar.set_length(episodes),
        Progress::Finished => bar.inc(1),
    })?;
    bar.finish_and_clear();
    let episodes = bar.position();
    for scenario in &evaluation.scenarios {
        for method in &scenario.methods {
            if let asyncshield_sim::eval::MethodStatus::Unavailable { reason } = &method.status {
                eprintln!("unavailable on {}: {reason}", scenario.name);
            }
        }
    }
    let written =
        asyncshield_sim::report::write(&evaluation, &args.out).context("writing the report")?;
    if !args.no_figure {
        match asyncshield_sim::figure::write_figure(&evaluation, &config.models, &args.out) {
            Ok(figure) => println!(
                "Fig. 3: {} seeds {:?} × {} methods → {} ({} MCAP files)",
                figure.scenario,
                figure.seeds,
                figure.methods.len(),
                figure.png.display(),
                figure.mcaps.len()
            ),
            Err(e) => eprintln!("Fig. 3 not written: {e}"),
        }
    }
    print!(
        "{}",
        std::fs::read_to_string(args.out.join("tables.md")).context("reading tables.md back")?
    );
    for path in written {
        println!("wrote {}", path.display());
    }
    println!(
        "{episodes} episodes in {:.1} s wall",
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// `template` with `{seed}` replaced, or with `-seed<N>` before the extension when several episodes run.
fn output_path(template: &Path, seed: u64, episodes: u64) -> PathBuf {
    let text = template.to_string_lossy();
    if text.contains("{seed}") {
        return PathBuf::from(text.replace("{seed}", &seed.to_string()));
    }
    if episodes == 1 {
        return template.to_owned();
    }
    let stem = template
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match template.extension() {
        Some(ext) => format!("{stem}-seed{seed}.{}", ext.to_string_lossy()),
        None => format!("{stem}-seed{seed}"),
    };
    template.with_file_name(name)
}
