//! The controller in closed loop with the simulator's world (vehicle, servo gimbal, target):
//! physics nobody in this crate wrote.

use std::path::Path;

use trackdrop_control::Rates as SimRates;
use trackdrop_geometry::frames::base_from_cam;
use trackdrop_messages::{BoundedVec, Track};
use trackdrop_sim::autopilot::{Autopilot, GimbalTarget};
use trackdrop_sim::scenario::Scenario;
use trackdrop_sim::world::World;

use super::*;

fn scenario(name: &str) -> Scenario {
    Scenario::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../deploy/scenarios/{name}.toml")),
    )
    .unwrap()
}

/// Flies `seconds` of the scenario with the gimbal driven by `Pointing` at 20 Hz from perfect
/// state and a track on the true target; returns the pointing errors (rad) after `settle_s`.
fn closed_loop(s: &Scenario, seconds: f64, settle_s: f64) -> Vec<f64> {
    let mut world = World::new(s.world.clone(), s.seed);
    let mut autopilot = Autopilot::new(true);
    let mut pointing = Pointing::new(PointingConfig::default());
    let steps_per_command = (0.05 / s.step_s).round() as usize;
    let mut errors = Vec::new();
    let mut k = 0;
    while world.time_s() < seconds {
        let now_ns = (world.time_s() * 1e9) as u64;
        if k % steps_per_command == 0 {
            let truth = world.truth();
            let q = truth.vehicle.ned_from_body;
            let mut uav = UavState {
                position_ned_m: truth.vehicle.position_ned_m.into(),
                velocity_ned_m_s: truth.vehicle.velocity_ned_m_s.into(),
                ned_from_body_wxyz: [q.w, q.i, q.j, q.k],
                body_rates_rad_s: truth.vehicle.body_rates_rad_s.into(),
                ..Default::default()
            };
            uav.header.stamp_ns = now_ns;
            let mut gimbal = GimbalState {
                yaw_rad: truth.gimbal.angles.yaw_rad,
                tilt_rad: truth.gimbal.angles.tilt_rad,
                ..Default::default()
            };
            gimbal.header.stamp_ns = now_ns;
            let mut list = BoundedVec::default();
            list.push(Track {
                id: 1,
                status: TrackStatus::Confirmed,
                position_ned_m: truth.target_ned_m.into(),
                velocity_ned_m_s: truth.target_velocity_ned_m_s.into(),
                last_update_ns: now_ns,
                ..Default::default()
            })
            .unwrap();
            let tracks = Tracks {
                primary_id: 1,
                has_primary: true,
                tracks: list,
                ..Default::default()
            };
            let (mode, rates) = pointing.command(now_ns, Some(&tracks), Some(&uav), Some(&gimbal));
            assert_eq!(mode, GimbalMode::Track);
            autopilot.point_gimbal(GimbalTarget::Rates(SimRates {
                yaw_rad_s: rates.yaw_rad_s,
                tilt_rad_s: rates.tilt_rad_s,
            }));
            if world.time_s() >= settle_s {
                let axis = q * (base_from_cam(truth.gimbal.angles) * Vector3::z());
                let to_target = (truth.target_ned_m - truth.vehicle.position_ned_m).normalize();
                errors.push(axis.angle(&to_target));
            }
        }
        let commands = autopilot.commands(&world, &s.mission, &s.gimbal_script);
        world.step(s.step_s, &commands);
        k += 1;
    }
    errors
}

#[test]
fn the_camera_stays_on_a_target_the_uav_flies_toward() {
    let errors = closed_loop(&scenario("drop-20m"), 10.0, 3.0);
    let worst = errors.iter().copied().fold(0.0, f64::max);
    assert!(worst < 2f64.to_radians(), "{} deg off", worst.to_degrees());
}

#[test]
fn through_nadir_the_damped_controller_keeps_the_target_in_the_middle_of_the_image() {
    // The look-at script in joint space loses this target by 0.22 rad at nadir (the yaw joint
    // must turn half a turn); the damped Jacobian of paper eq 28 crosses it smoothly. The
    // target passes below at 12 s; by 11 s the controller has acquired it from 60 deg off.
    let errors = closed_loop(&scenario("gimbal-line"), 24.0, 11.0);
    let worst = errors.iter().copied().fold(0.0, f64::max);
    assert!(worst < 3f64.to_radians(), "{} deg off", worst.to_degrees());
}

#[test]
fn without_a_track_it_searches_and_without_state_it_holds() {
    let mut pointing = Pointing::new(PointingConfig::default());
    let mut uav = UavState {
        ned_from_body_wxyz: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    };
    uav.header.stamp_ns = 1_000;
    let mut gimbal = GimbalState {
        yaw_rad: 1.2,
        tilt_rad: 0.2,
        ..Default::default()
    };
    gimbal.header.stamp_ns = 1_000;
    let (mode, rates) = pointing.command(2_000, None, Some(&uav), Some(&gimbal));
    assert_eq!(mode, GimbalMode::Search);
    assert!(rates.yaw_rad_s < 0.0, "past the sweep's edge it turns back");
    assert!(rates.tilt_rad_s > 0.0, "toward the search tilt");
    let (mode, rates) = pointing.command(2_000_000_000, None, Some(&uav), Some(&gimbal));
    assert_eq!(
        (mode, rates),
        (GimbalMode::Hold, Rates::default()),
        "stale state"
    );
    assert_eq!(pointing.command(0, None, None, None).0, GimbalMode::Hold);
}
