//! `trackdrop sim`: a scenario in real time as the simulator service (camera frames and truth
//! on the bus, the autopilot on MAVLink), or as its world and camera only over an external
//! autopilot's vehicle (`--follow`, ArduPilot SITL), or `--fast` in-process as fast as the CPU
//! allows.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use opencv::core::Vector;
use opencv::imgcodecs;
use trackdrop_ballistics::dispersion::Spread;
use trackdrop_render::SimCamera;
use trackdrop_sim::scenario::{run_scripted, run_scripted_with, Scenario};

#[derive(clap::Args)]
pub struct SimArgs {
    /// A scenario file (deploy/scenarios/*.toml).
    #[arg(long)]
    scenario: PathBuf,
    /// Run in-process as fast as possible on the scenario's own scripts, print the outcome and
    /// the speed, and exit.
    #[arg(long)]
    fast: bool,
    /// With --fast: render the camera too (its cost is most of a run's).
    #[arg(long, requires = "fast")]
    render: bool,
    /// With --fast --render: write every n-th frame as PNG into this folder.
    #[arg(long, requires = "render")]
    frames: Option<PathBuf>,
    #[arg(long, default_value_t = 30, requires = "frames")]
    every: u64,
    /// With --fast: play the scenario with this many seeds (its own and the next ones) and
    /// report the impacts' spread.
    #[arg(long, requires = "fast", conflicts_with = "render")]
    runs: Option<u64>,
    /// Vehicle id on the bus (real-time mode).
    #[arg(long, env = "TRACKDROP_VEHICLE", default_value = "uav1")]
    vehicle: String,
    /// Override the scenario's MAVLink endpoints (real-time mode).
    #[arg(long)]
    tcp_listen: Option<String>,
    #[arg(long)]
    udp_send: Option<String>,
    /// Be the world and camera only, over the vehicle of the autopilot at this MAVLink
    /// connection (ArduPilot SITL's SERIAL1: `tcpout:127.0.0.1:5762`), as the `world` role of
    /// the simulator service with its `[external]` defaults (docs/simulator.md).
    #[arg(long, conflicts_with_all = ["fast", "tcp_listen", "udp_send"])]
    follow: Option<String>,
    /// With --follow: start the scene when the vehicle first climbs past this height.
    #[arg(long, requires = "follow")]
    scene_starts_at_height_m: Option<f64>,
}

pub fn run(args: &SimArgs) -> anyhow::Result<()> {
    if args.fast {
        return fast(args);
    }
    // The simulator service itself runs, with a config from these arguments: the scenario's
    // path absolute, as a config file's paths are relative to its own folder.
    let scenario = std::path::absolute(&args.scenario)
        .with_context(|| format!("cannot resolve {}", args.scenario.display()))?;
    let mut config = toml::Table::new();
    config.insert("scenario".into(), scenario.display().to_string().into());
    for (key, value) in [
        ("tcp_listen", &args.tcp_listen),
        ("udp_send", &args.udp_send),
    ] {
        if let Some(value) = value {
            config.insert(key.into(), value.clone().into());
        }
    }
    if let Some(connection) = &args.follow {
        config.insert("role".into(), "world".into());
        let mut external = toml::Table::new();
        external.insert("connection".into(), connection.clone().into());
        if let Some(height) = args.scene_starts_at_height_m {
            external.insert("scene_starts_at_height_m".into(), height.into());
        }
        config.insert("external".into(), external.into());
    }
    let file = tempfile::Builder::new()
        .prefix("trackdrop-sim-")
        .suffix(".toml")
        .tempfile()
        .context("cannot write the simulator's config")?;
    std::fs::write(file.path(), toml::to_string(&config)?)
        .context("cannot write the simulator's config")?;
    let binary = trackdrop_supervision::child::resolve_binary(Path::new("trackdrop-sim"))?;
    // Signals reach the whole foreground process group, so the simulator stops with us.
    let status = std::process::Command::new(binary)
        .arg("--config")
        .arg(file.path())
        .args(["--vehicle", &args.vehicle])
        .status()
        .context("cannot start trackdrop-sim")?;
    drop(file);
    match status.code() {
        Some(0) => Ok(()),
        Some(code) => std::process::exit(code),
        None => anyhow::bail!("trackdrop-sim ended by a signal ({status})"),
    }
}

fn fast(args: &SimArgs) -> anyhow::Result<()> {
    let scenario = Scenario::load(&args.scenario)?;
    if let Some(runs) = args.runs {
        return monte_carlo(&scenario, runs);
    }
    let mut camera = if args.render {
        Some(SimCamera::new(&scenario)?)
    } else {
        None
    };
    if let Some(dir) = &args.frames {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut frames = 0u64;
    let mut failure = None;
    let started = Instant::now();
    let record = run_scripted_with(&scenario, 0.1, |world| {
        let Some(camera) = camera.as_mut() else {
            return;
        };
        let Some(index) = camera.exposure_due(world.time_s()) else {
            return;
        };
        match camera.render(world.scene(), &world.true_pose(), index) {
            Ok(image) => {
                frames += 1;
                if let Some(dir) = &args.frames {
                    if index % args.every == 0 {
                        if let Err(e) = save_png(&dir.join(format!("frame-{index:05}.png")), &image)
                        {
                            failure.get_or_insert(e);
                        }
                    }
                }
            }
            Err(e) => {
                failure.get_or_insert(e.into());
            }
        }
    });
    let wall_s = started.elapsed().as_secs_f64();
    if let Some(e) = failure {
        return Err(e);
    }
    let simulated_s = record.steps as f64 * scenario.step_s;
    println!("scenario          {}", scenario.name);
    println!(
        "simulated         {simulated_s:.1} s in {} steps of {} s",
        record.steps, scenario.step_s
    );
    println!("wall              {wall_s:.3} s");
    println!("speed             {:.0}x real time", simulated_s / wall_s);
    if camera.is_some() {
        println!(
            "frames rendered   {frames} ({:.1} ms each, all in)",
            wall_s * 1e3 / frames.max(1) as f64
        );
    }
    match record.impact {
        Some(impact) => println!(
            "impact            t = {:.2} s at ({:.2}, {:.2}) m, target at ({:.2}, {:.2}) m: miss {:.3} m",
            impact.time_s,
            impact.point_ned_m.x,
            impact.point_ned_m.y,
            impact.target_ned_m.x,
            impact.target_ned_m.y,
            impact.miss_m
        ),
        None => println!("impact            none (the scenario does not release)"),
    }
    Ok(())
}

fn monte_carlo(scenario: &Scenario, runs: u64) -> anyhow::Result<()> {
    anyhow::ensure!(runs > 0, "--runs must be at least 1");
    let started = Instant::now();
    let mut impacts = Vec::new();
    for i in 0..runs {
        let seeded = Scenario {
            seed: scenario.seed + i,
            ..scenario.clone()
        };
        if let Some(impact) = run_scripted(&seeded, f64::INFINITY).impact {
            let d = impact.point_ned_m - impact.target_ned_m;
            impacts.push((impact.miss_m, nalgebra::Vector3::new(d.x, d.y, 0.0)));
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    println!(
        "scenario          {} x {runs} seeds from {}",
        scenario.name, scenario.seed
    );
    println!(
        "impacts           {} ({} runs without one)",
        impacts.len(),
        runs - impacts.len() as u64
    );
    if let Some(spread) = Spread::of(&impacts) {
        print!("{spread}");
    }
    println!("wall              {wall_s:.2} s");
    Ok(())
}

fn save_png(path: &Path, image: &opencv::core::Mat) -> anyhow::Result<()> {
    let written = imgcodecs::imwrite(path, image, &Vector::new())?;
    anyhow::ensure!(written, "OpenCV could not write {}", path.display());
    Ok(())
}
