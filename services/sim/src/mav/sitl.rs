//! What only a simulator says, as ArduPilot SITL says it: the physics' truth in SIM_STATE
//! (`SIM::sim_state_send`, `libraries/SITL/SITL.cpp`), the servo outputs in SERVO_OUTPUT_RAW
//! (`GCS_MAVLINK::send_servo_output_raw`, `GCS_Common.cpp`) with the gripper's pulse as
//! `AP_Gripper_Servo` sets it, and its SIM_ parameters for the air and the clock, answered to
//! PARAM_REQUEST_READ (`GCS_Param.cpp`: by name, index -1 echoed, nothing for a name it does
//! not have).

use mavlink::dialects::ardupilotmega::{
    MavMessage, MavParamType, PARAM_REQUEST_READ_DATA, PARAM_VALUE_DATA, SERVO_OUTPUT_RAW_DATA,
    SIM_STATE_DATA,
};
use nalgebra::Vector3;
use trackdrop_ballistics::STANDARD_GRAVITY_M_S2;
use trackdrop_geometry::geodesy::Home;
use trackdrop_mavlink::units::deg_e7_from_deg;
use trackdrop_sim::world::World;

use crate::follow::gripper::{GRIP_GRAB_PWM, GRIP_RELEASE_PWM};

/// The physics' truth: attitude, body rates, specific force in the body frame, position
/// (ArduPilot fills the float latitude and longitude with degrees times 1e7 too), altitude
/// above mean sea level and the NED velocity.
pub fn sim_state(world: &World, home: &Home) -> MavMessage {
    let v = world.vehicle();
    let q = v.ned_from_body;
    let (roll, pitch, yaw) = q.euler_angles();
    let gravity = Vector3::new(0.0, 0.0, STANDARD_GRAVITY_M_S2);
    let specific_force = q.inverse() * (v.acceleration_ned_m_s2 - gravity);
    let wgs = home.to_wgs84(&v.position_ned_m);
    let lat = deg_e7_from_deg(wgs.latitude_deg).unwrap_or_default();
    let lon = deg_e7_from_deg(wgs.longitude_deg).unwrap_or_default();
    let w = v.body_rates_rad_s;
    MavMessage::SIM_STATE(SIM_STATE_DATA {
        q1: q.w as f32,
        q2: q.i as f32,
        q3: q.j as f32,
        q4: q.k as f32,
        roll: roll as f32,
        pitch: pitch as f32,
        yaw: yaw as f32,
        xacc: specific_force.x as f32,
        yacc: specific_force.y as f32,
        zacc: specific_force.z as f32,
        xgyro: w.x as f32,
        ygyro: w.y as f32,
        zgyro: w.z as f32,
        lat: lat as f32,
        lon: lon as f32,
        alt: wgs.altitude_m as f32,
        std_dev_horz: 0.0,
        std_dev_vert: 0.0,
        vn: v.velocity_ned_m_s.x as f32,
        ve: v.velocity_ned_m_s.y as f32,
        vd: v.velocity_ned_m_s.z as f32,
        lat_int: lat,
        lon_int: lon,
    })
}

/// The outputs: four motors (1000 us disarmed, a hover's 1500 armed) and the gripper on
/// SERVO9 (`SITL_GRIPPER_SERVO`).
pub fn servo_output(world: &World, armed: bool, gripper_open: bool) -> MavMessage {
    let motor = if armed { 1500 } else { 1000 };
    MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
        // AP_HAL::micros(): 32 bits of microseconds since boot.
        time_usec: (world.time_s() * 1e6) as u64 as u32,
        servo1_raw: motor,
        servo2_raw: motor,
        servo3_raw: motor,
        servo4_raw: motor,
        servo9_raw: match gripper_open {
            true => GRIP_RELEASE_PWM,
            false => GRIP_GRAB_PWM,
        },
        port: 0,
        ..Default::default()
    })
}

/// The answer to a PARAM_REQUEST_READ for one of the simulator's own parameters: real time,
/// and the scenario's mean wind as SITL would be set for it (uniform with height, no
/// turbulence).
pub fn param_value(request: &PARAM_REQUEST_READ_DATA, world: &World) -> Option<MavMessage> {
    let name = request.param_id.to_str().ok()?;
    let wind = world.config().wind.mean_ned_m_s;
    let horizontal = wind.xy().norm();
    let value = match name {
        "SIM_SPEEDUP" => 1.0,
        "SIM_WIND_SPD" => wind.norm(),
        // Where it comes from: against the air's motion.
        "SIM_WIND_DIR" => (-wind.y).atan2(-wind.x).to_degrees().rem_euclid(360.0),
        "SIM_WIND_DIR_Z" => (-wind.z).atan2(horizontal).to_degrees(),
        "SIM_WIND_TURB" => 0.0,
        "SIM_WIND_T" => 1.0,
        _ => return None,
    };
    Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
        param_value: value as f32,
        param_count: 6,
        param_index: request.param_index as u16,
        param_id: request.param_id,
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }))
}

#[cfg(test)]
mod tests {
    use mavlink::dialects::ardupilotmega::PARAM_REQUEST_READ_DATA;
    use trackdrop_sim::scenario::Scenario;

    use super::*;
    use crate::follow::params::{SitlParams, Verdict};

    fn world() -> World {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../deploy/scenarios/drop-20m.toml"
        );
        let scenario = Scenario::load(std::path::Path::new(path)).unwrap();
        World::new(scenario.world, scenario.seed)
    }

    /// The vehicle half says its wind as SITL would be set for it, and the world's reading of
    /// SITL's parameters gives the scenario's wind back: one sign wrong on either side and it
    /// blows the other way.
    #[test]
    fn the_world_reads_back_the_wind_the_vehicle_half_says() {
        let world = world();
        let mut params = SitlParams::default();
        for request in params.requests(0, 1, 1) {
            let MavMessage::PARAM_REQUEST_READ(r) = request else {
                panic!("{request:?}");
            };
            let Some(MavMessage::PARAM_VALUE(v)) = param_value(&r, &world) else {
                panic!("no answer to {:?}", r.param_id.to_str());
            };
            assert_eq!(v.param_index, u16::MAX, "the index -1 echoed");
            assert!(params.answered(&v));
        }
        let Some(Verdict::Simulated(air)) = params.verdict(0) else {
            panic!("{:?}", params.verdict(0));
        };
        let wanted = world.config().wind.mean_ned_m_s;
        assert!(
            (air.mean_ned_m_s - wanted).norm() < 1e-5,
            "{} against {wanted}",
            air.mean_ned_m_s
        );
        let unknown = PARAM_REQUEST_READ_DATA {
            param_index: -1,
            param_id: "SIM_NOPE".into(),
            ..Default::default()
        };
        assert_eq!(param_value(&unknown, &world), None);
    }

    #[test]
    fn the_gripper_output_opens_at_the_release_command() {
        let world = world();
        let pwm = |open| match servo_output(&world, true, open) {
            MavMessage::SERVO_OUTPUT_RAW(s) => s.servo9_raw,
            other => panic!("{other:?}"),
        };
        assert_eq!((pwm(false), pwm(true)), (GRIP_GRAB_PWM, GRIP_RELEASE_PWM));
    }
}
