//! Observations from the rendering simulator, with their truth: a scenario of deploy/scenarios
//! through the pipeline's sensing half (rendered pixels, colour detector, the geolocator's pose
//! interpolation), each observation scored against where the target was when its frame was
//! exposed. The gimbal follows the scenario's own script, so the errors are the pipeline's
//! alone, not those of a controller closing the loop on them.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use trackdrop_sim::autopilot::Autopilot;
use trackdrop_sim::observations::Simulated;
use trackdrop_sim::scenario::Scenario;
use trackdrop_sim::target::TargetMotion;
use trackdrop_sim::world::World;

use crate::sensing::Sensing;
use crate::LabError;

pub fn load(path: &Path) -> Result<Scenario, LabError> {
    Scenario::load(path).map_err(|source| LabError::RenderedScenario {
        path: path.to_owned(),
        source: Box::new(source),
    })
}

/// Every observation of one run of `scenario`, in the order the geolocator finished them.
pub fn observe(scenario: &Scenario) -> Result<Vec<Simulated>, LabError> {
    let mut world = World::new(scenario.world.clone(), scenario.seed);
    let mut autopilot = Autopilot::new(scenario.airborne_at_start());
    let mut sensing = Sensing::new(scenario)?;
    let mut truth_by_frame: HashMap<u64, (Vector3<f64>, Vector3<f64>)> = HashMap::new();
    let mut out = Vec::new();
    while world.time_s() < scenario.duration_s {
        let sensed = sensing.step(&mut world)?;
        if let Some(frame) = sensed.exposed {
            let truth = world.truth();
            truth_by_frame.insert(frame, (truth.target_ned_m, truth.target_velocity_ned_m_s));
        }
        for o in sensed.observations {
            // A frame can hold more than one detection; each is scored against that frame.
            let &(truth_ned_m, truth_velocity_ned_m_s) = truth_by_frame
                .get(&o.frame_seq)
                .ok_or(LabError::UnexposedFrame(o.frame_seq))?;
            let observation = trackdrop_fusion::messages::observation(&o);
            out.push(Simulated {
                error_m: (observation.point_ned_m - truth_ned_m).xy().norm(),
                observation,
                truth_ned_m,
                truth_velocity_ned_m_s,
            });
        }
        let commands = autopilot.commands(&world, &scenario.mission, &scenario.gimbal_script);
        world.step(scenario.step_s, &commands);
    }
    Ok(out)
}

/// `scenario` with another seed and its target's speed, weave and turn drawn anew within 30%
/// of its own: a training run of the same kind as the scenario, not the scenario.
pub fn varied(scenario: &Scenario, rng: &mut ChaCha8Rng) -> Scenario {
    let mut scale = || rng.gen_range(0.7..1.3);
    let mut varied = scenario.clone();
    varied.seed = scenario.seed.wrapping_mul(7919).wrapping_add(1);
    let motion = &mut varied.world.target.motion;
    match motion {
        TargetMotion::Stopped { .. } => {}
        TargetMotion::ConstantVelocity {
            velocity_ned_m_s, ..
        } => *velocity_ned_m_s *= scale(),
        TargetMotion::Weaving {
            velocity_ned_m_s,
            amplitude_m,
            period_s,
            ..
        } => {
            *velocity_ned_m_s *= scale();
            *amplitude_m *= scale();
            *period_s *= scale();
        }
        TargetMotion::Turning {
            radius_m,
            speed_m_s,
            ..
        } => {
            *radius_m *= scale();
            *speed_m_s *= scale();
        }
        TargetMotion::Accelerating {
            acceleration_ned_m_s2,
            ..
        } => *acceleration_ned_m_s2 *= scale(),
    }
    varied
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use trackdrop_sim::sensors::SensorModel;

    use super::*;

    fn test1(seconds: f64) -> Scenario {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios/test1.toml");
        Scenario {
            duration_s: seconds,
            ..load(&path).expect("the shipped scenario loads")
        }
    }

    fn mean_error(observations: &[Simulated]) -> f64 {
        observations.iter().map(|o| o.error_m).sum::<f64>() / observations.len() as f64
    }

    #[test]
    fn with_perfect_sensors_the_rendered_chain_finds_the_target_within_centimetres() {
        let mut scenario = test1(4.0);
        scenario.world.sensors = SensorModel::perfect();
        let observations = observe(&scenario).unwrap();
        // 15 Hz for 4 s, less the first frames while the pose histories fill.
        assert!(observations.len() > 50, "{}", observations.len());
        // Scored against the truth at each frame's exposure: a frame paired with the wrong
        // time would be off by the target's 1.5 m/s times the mistake.
        assert!(
            mean_error(&observations) < 0.05,
            "{}",
            mean_error(&observations)
        );
        for o in &observations {
            assert!((o.observation.point_ned_m - o.truth_ned_m).xy().norm() < 0.15);
        }
    }

    #[test]
    fn the_sensors_errors_reach_the_observations() {
        let observations = observe(&test1(4.0)).unwrap();
        assert!(
            mean_error(&observations) > 0.1,
            "{}",
            mean_error(&observations)
        );
    }

    #[test]
    fn a_varied_scenario_keeps_its_kind_and_changes_its_seed_and_motion() {
        let scenario = test1(40.0);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let varied = varied(&scenario, &mut rng);
        assert_ne!(varied.seed, scenario.seed);
        let (
            TargetMotion::ConstantVelocity {
                velocity_ned_m_s: a,
                ..
            },
            TargetMotion::ConstantVelocity {
                velocity_ned_m_s: b,
                ..
            },
        ) = (scenario.world.target.motion, varied.world.target.motion)
        else {
            panic!("the motion's kind changed");
        };
        let ratio = b.norm() / a.norm();
        assert!((0.7..1.3).contains(&ratio) && ratio != 1.0, "{ratio}");
        assert!((b.normalize() - a.normalize()).norm() < 1e-12);
    }
}
