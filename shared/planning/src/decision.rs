//! The planner's judgement, pure: approach guidance onto the target's track, paper eq 3 for
//! when to let go, the predicted dispersion, and the safety envelope. It never releases on
//! its own: every release needs the operator's authorization (see `authorization`), and
//! every "no" carries its reason.

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use trackdrop_ballistics::dispersion::{dispersion, Dispersion, Lever, Uncertainty};
use trackdrop_ballistics::fall::impact;
use trackdrop_ballistics::release::{solve, ReleaseError, ReleaseProblem, ReleaseSolution};
use trackdrop_ballistics::{Drag, Environment, PayloadState};
use trackdrop_config::{require, require_ordered, require_positive, Invalid, ServiceConfig};
use trackdrop_messages::{
    GuidanceSetpoint, Health, PlannerState, RefusalReason, ReleaseCommand, ReleasePlan,
    ServiceState, SetpointKind, SupervisedState, Track, TrackStatus, UavState, VehicleStatus,
};

use crate::target_fit::{Fit, TargetFit};
use crate::turn::Noise;
use crate::uav_velocity::{Estimate, UavVelocity};
use crate::wander::Wander;
use trackdrop_authorization::Authorizer;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Height above the ground to release from; the approach holds it.
    pub release_height_m: f64,
    pub height_window_m: [f64; 2],
    pub speed_window_m_s: [f64; 2],
    /// The approach comes up behind the target at this speed relative to it.
    pub closing_speed_m_s: f64,
    /// Falling back for a new pass, the vehicle keeps to the target's line with this gain on
    /// its distance from it.
    pub lateral_gain_per_s: f64,
    pub height_gain_per_s: f64,
    pub max_speed_m_s: f64,
    pub ground_down_m: f64,
    pub drag: Drag,
    pub wind_ned_m_s: [f64; 3],
    /// From the release command to the payload leaving the hook.
    pub release_latency_s: f64,
    /// Largest predicted miss (eq 3) that counts as on target: the most a release may be
    /// planned to miss by. A plan that cannot do better is a vehicle off the target's line
    /// (the slow turn of the envelope, planned 0.4-0.7 m off, landed at CEP50 0.8-1.6 m); the
    /// course-holding targets' plans stay within 0.3 m.
    pub hit_radius_m: f64,
    /// Largest predicted R95 (the radius around the target holding 95% of the predicted
    /// impacts) allowed to release: the campaign's goal, so that a release goes only when the
    /// prediction says it meets it.
    pub max_r95_m: f64,
    /// Per horizontal axis, of the UAV's velocity as the planner takes it (a line through the
    /// readings of `uav_velocity_window_s`), beyond what the line's own residuals show: an
    /// error the readings share (an estimator's bias), m/s.
    pub uav_velocity_sigma_m_s: f64,
    /// The UAV's velocity at the release is a line through its readings over this window, at
    /// the newest (0: the newest reading alone).
    pub uav_velocity_window_s: f64,
    pub height_sigma_m: f64,
    /// The slow error of the UAV's position, from which the target is located (see
    /// `wander`): a GNSS's wandering bias.
    pub position_wander: Wander,
    pub drag_sigma_fraction: f64,
    pub wind_sigma_m_s: f64,
    pub latency_sigma_s: f64,
    pub dispersion_samples: usize,
    pub max_track_age_s: f64,
    pub max_state_age_s: f64,
    pub max_health_age_s: f64,
    /// The impact must fall inside this polygon (north, east; metres; any orientation).
    pub geofence_ned_m: Vec<[f64; 2]>,
    /// Services the supervisor must report running and healthy for a release.
    pub required_services: Vec<String>,
    /// The target's line is fitted over this much of the track (see `target_fit`).
    pub fit_window_s: f64,
    /// Its turn rate over this much (see `turn`); 0: the target is taken not to turn.
    pub turn_window_s: f64,
    pub fit_variance_inflation: f64,
    /// Of a turn rate's variance as the dispersion draws it when the rate is taken (beyond
    /// the turn fit's own, which its significance rule uses): the fitted rate bends with the
    /// track's slow errors, which the residuals of its 10 s do not show. Measured on the
    /// simulator's calibration seeds: over 100 releases a cell, the rates of the 3 m/s and the
    /// slow turns spread 2.3-2.7 times their sigma (docs/results.md).
    pub turn_rate_variance_inflation: f64,
    /// Until the fit spans this long, no guidance and no release (refused as `TrackStale`).
    pub min_track_age_s: f64,
    /// Until the track has been seen this long, no release (refused as `TrackStale`): a
    /// manoeuvre shows only over its own time (the envelope's weave sways over 8 s), and a
    /// younger track's fit is a line through part of a sway, which a release at 1 m/s of
    /// sideways speed missed by 4 m.
    pub min_release_track_age_s: f64,
    /// Turn the nose along the target's track during the approach.
    pub align_yaw: bool,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            release_height_m: 20.0,
            height_window_m: [15.0, 30.0],
            speed_window_m_s: [0.0, 10.0],
            closing_speed_m_s: 4.0,
            lateral_gain_per_s: 0.5,
            height_gain_per_s: 0.5,
            max_speed_m_s: 10.0,
            ground_down_m: 0.0,
            drag: Drag::Linear { k_per_s: 0.05 },
            wind_ned_m_s: [0.0; 3],
            release_latency_s: 0.05,
            hit_radius_m: 0.35,
            max_r95_m: 1.0,
            // Calibrated on the simulator (docs/results.md): each the size of its error source
            // there, the UAV's velocity known from the line's residuals alone.
            uav_velocity_sigma_m_s: 0.0,
            uav_velocity_window_s: 1.0,
            height_sigma_m: 0.5,
            position_wander: Wander {
                sigma_m: 0.3,
                time_constant_s: 60.0,
            },
            drag_sigma_fraction: 0.1,
            wind_sigma_m_s: 0.5,
            latency_sigma_s: 0.01,
            dispersion_samples: 200,
            max_track_age_s: 0.3,
            max_state_age_s: 0.3,
            max_health_age_s: 2.0,
            geofence_ned_m: vec![
                [-200.0, -200.0],
                [200.0, -200.0],
                [200.0, 200.0],
                [-200.0, 200.0],
            ],
            required_services: Vec::new(),
            fit_window_s: 3.0,
            turn_window_s: 10.0,
            fit_variance_inflation: 4.0,
            turn_rate_variance_inflation: 6.0,
            min_track_age_s: 1.5,
            min_release_track_age_s: 6.0,
            align_yaw: false,
        }
    }
}

impl ServiceConfig for PlannerConfig {
    fn validate(&self) -> Result<(), Invalid> {
        require_ordered("height_window_m", self.height_window_m)?;
        require_ordered("speed_window_m_s", self.speed_window_m_s)?;
        require(
            self.geofence_ned_m.len() >= 3,
            "geofence_ned_m",
            &self.geofence_ned_m,
            "needs at least three corners",
        )?;
        let positive = [
            ("release_height_m", self.release_height_m),
            ("hit_radius_m", self.hit_radius_m),
            ("max_r95_m", self.max_r95_m),
            ("max_speed_m_s", self.max_speed_m_s),
            ("max_track_age_s", self.max_track_age_s),
            ("max_state_age_s", self.max_state_age_s),
        ];
        require_positive(&positive)?;
        require(
            self.dispersion_samples >= 10,
            "dispersion_samples",
            self.dispersion_samples,
            "must be at least 10",
        )
    }
}

/// Everything the planner looks at, at one moment.
pub struct Inputs<'a> {
    pub now_ns: u64,
    pub now_unix_ms: u64,
    /// The fused primary target.
    pub track: Option<&'a Track>,
    pub uav: Option<&'a UavState>,
    pub health: Option<&'a Health>,
    /// The autopilot bridge's word on the vehicle: the pilot's overrides.
    pub vehicle: Option<&'a VehicleStatus>,
}

/// What the planner wants now.
pub struct Decision {
    pub plan: ReleasePlan,
    pub guidance: Option<GuidanceSetpoint>,
    pub release: Option<ReleaseCommand>,
    /// With a release, the predicted scatter of its impacts that the gate let through.
    pub predicted: Option<Dispersion>,
}

pub struct Planner {
    config: PlannerConfig,
    released: bool,
    plans: u64,
    /// Too close to (or past) the target to release on this pass: falling back behind it.
    repositioning: bool,
    fit: TargetFit,
    uav_velocity: UavVelocity,
    takeover: Takeover,
}

/// The pilot's (or a ground station's) last takeover, and whether the operator has decided
/// again since.
#[derive(Debug, Default)]
struct Takeover {
    /// The newest pilot override seen (companion clock).
    last_override_ns: u64,
    /// Since that override, the authorizer's count of accepted authorizations: while it has
    /// not grown, the operator has not decided again.
    at_accepted: Option<u64>,
}

impl Takeover {
    /// Whether the pilot has the vehicle: no guidance and no release until the operator
    /// authorizes again after a takeover.
    fn holds(&mut self, vehicle: Option<&VehicleStatus>, authorizer: &Authorizer) -> bool {
        if let Some(at) = vehicle
            .map(|v| v.pilot_override_ns)
            .filter(|&at| at > self.last_override_ns)
        {
            self.last_override_ns = at;
            self.at_accepted = Some(authorizer.accepted());
        }
        self.at_accepted == Some(authorizer.accepted())
    }
}

/// A state without a finite position or velocity is no state: flown by, it would send the
/// autopilot a NaN setpoint, and held in the turn fit's window, a NaN fit for 10 s.
fn finite(uav: &UavState) -> bool {
    uav.position_ned_m
        .iter()
        .chain(&uav.velocity_ned_m_s)
        .all(|v| v.is_finite())
}

/// A horizontal offset (or its rate) from the UAV over the UAV's height above the ground: how
/// far a metre of height error moves a point located along that line of sight.
fn per_height(c: &PlannerConfig, uav_down_m: f64, offset: Vector3<f64>) -> Vector3<f64> {
    // Below a metre the line of sight is no guide to the track's error (nor is the track).
    let height = (c.ground_down_m - uav_down_m).max(1.0);
    Vector3::new(offset.x, offset.y, 0.0) / height
}

/// The UAV's horizontal offset to the track over its height above the ground, as the turn fit
/// takes a sample (see `turn::Sighting`).
fn sight_per_height(c: &PlannerConfig, track: &Track, uav: &UavState) -> Vector2<f64> {
    let uav_p = Vector3::from(uav.position_ned_m);
    per_height(c, uav_p.z, Vector3::from(track.position_ned_m) - uav_p).xy()
}

/// Even-odd rule.
fn inside(polygon: &[[f64; 2]], p: Vector2<f64>) -> bool {
    let mut inside = false;
    for i in 0..polygon.len() {
        let (a, b) = (polygon[i], polygon[(i + 1) % polygon.len()]);
        if (a[1] > p.y) != (b[1] > p.y) {
            let x = a[0] + (p.y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p.x < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// Approach: from behind the target, closing on it at the configured speed, at the release
/// height, flown straight at where it will be when a payload let go at the end of that
/// closing lands (upwind of it by the wind's `drift_m` of the payload). Closer than the
/// payload's throw (or past the target), it falls back first, for a new pass.
pub(crate) fn approach(
    c: &PlannerConfig,
    repositioning: &mut bool,
    fit: &Fit,
    uav: &UavState,
    drift_m: Vector2<f64>,
) -> GuidanceSetpoint {
    let uav_p = Vector3::from(uav.position_ned_m);
    // In vacuum the payload keeps the UAV's velocity, so relative to the target it travels
    // (closing speed x fall time): the gap at the release.
    let fall_s = (2.0 * c.release_height_m / trackdrop_ballistics::STANDARD_GRAVITY_M_S2).sqrt();
    let target = fit.target();
    let to_target = (fit.position_ned_m - uav_p).xy();
    let along = fit
        .velocity_ned_m_s
        .xy()
        .try_normalize(0.3)
        .or_else(|| to_target.try_normalize(1e-3))
        .unwrap_or(Vector2::x());
    let gap = to_target.dot(&along);
    let throw_m = c.closing_speed_m_s * fall_s;
    if gap < throw_m - 2.0 {
        *repositioning = true;
    } else if gap > throw_m + 10.0 {
        *repositioning = false;
    }
    let mut horizontal = if *repositioning {
        // Back along the target's line, kept on it, until the gap allows a pass.
        let behind = target.velocity_ned_m_s.xy() - along * c.closing_speed_m_s;
        let off_line = to_target - along * gap;
        behind + off_line * c.lateral_gain_per_s
    } else {
        // Closing at the closing speed, the release comes when the gap is down to the throw,
        // and the payload lands a fall after it: `gap / closing` from now, and the latency.
        // Flown straight at where the target will be then, the vehicle's velocity at the
        // release carries the payload there, and eq 3's straight-flight prediction of the
        // release is the flight itself. A turning target's aim point stays put as the time to
        // it runs down, so the line holds through a turn (a vehicle flying the target's turn
        // instead gives its payload the turn's sideways velocity, `rate x throw`, and lands it
        // outside the turn). The time is not held to a fall: drag shortens the throw, so the
        // release comes a little inside it, and the velocity must not change there. Less than
        // half a fall away the vehicle is past any release (it falls back before); the bound
        // only keeps the division finite.
        let to_impact_s = (gap / c.closing_speed_m_s).max(0.5 * fall_s) + c.release_latency_s;
        let aim = target.at(to_impact_s).xy() - drift_m;
        (aim - uav_p.xy()) / to_impact_s
    };
    if horizontal.norm() > c.max_speed_m_s {
        horizontal *= c.max_speed_m_s / horizontal.norm();
    }
    let wanted_down = c.ground_down_m - c.release_height_m;
    let vertical = (c.height_gain_per_s * (wanted_down - uav_p.z)).clamp(-2.0, 2.0);
    GuidanceSetpoint {
        kind: SetpointKind::Velocity,
        velocity_ned_m_s: [horizontal.x, horizontal.y, vertical],
        // Turning the vehicle faster than the gimbal can turn back would lose the target.
        yaw_rad: if c.align_yaw {
            along.y.atan2(along.x)
        } else {
            f64::NAN
        },
        ..Default::default()
    }
}

impl Planner {
    pub fn new(config: PlannerConfig) -> Self {
        Self {
            released: false,
            plans: 0,
            repositioning: false,
            fit: TargetFit::new(
                config.fit_window_s,
                config.turn_window_s,
                Noise {
                    inflation: config.fit_variance_inflation,
                    height_sigma_m: config.height_sigma_m,
                },
                config.position_wander,
            ),
            uav_velocity: UavVelocity::new(config.uav_velocity_window_s),
            takeover: Takeover::default(),
            config,
        }
    }

    fn environment(&self) -> Environment {
        Environment::new(self.config.drag, self.config.wind_ned_m_s.into())
    }

    fn problem(
        &self,
        fit: &Fit,
        uav: &UavState,
        uav_v: Vector3<f64>,
        now_ns: u64,
    ) -> ReleaseProblem {
        // The UAV's state is as old as its stamp: carry it to now as well.
        let uav_ahead = now_ns.saturating_sub(uav.header.stamp_ns) as f64 * 1e-9;
        ReleaseProblem {
            uav_position_ned_m: Vector3::from(uav.position_ned_m) + uav_v * uav_ahead,
            uav_velocity_ned_m_s: uav_v,
            target: fit.target(),
            ground_down_m: self.config.ground_down_m,
            latency_s: self.config.release_latency_s,
            horizon_s: 3.0,
            hit_radius_m: self.config.hit_radius_m,
        }
    }

    /// How far the wind carries a payload let go now, at the release height, from where it
    /// would land in still air: the approach aims off by it.
    fn wind_drift(&self, uav: &UavState, uav_v: Vector3<f64>) -> Vector2<f64> {
        let c = &self.config;
        let release = PayloadState {
            position_ned_m: Vector3::new(
                uav.position_ned_m[0],
                uav.position_ned_m[1],
                c.ground_down_m - c.release_height_m,
            ),
            velocity_ned_m_s: uav_v,
        };
        let still = Environment::new(c.drag, Vector3::zeros());
        match (
            impact(&self.environment(), &release, c.ground_down_m),
            impact(&still, &release, c.ground_down_m),
        ) {
            (Ok(windy), Ok(still)) => (windy.position_ned_m - still.position_ned_m).xy(),
            _ => Vector2::zeros(),
        }
    }

    /// The scatter of the impacts if the release goes as planned; none if the model cannot
    /// say (which the gate takes as too wide).
    fn predicted_dispersion(
        &self,
        seed: u64,
        now_ns: u64,
        fit: &Fit,
        uav_v: &Estimate,
        problem: &ReleaseProblem,
        solution: &ReleaseSolution,
    ) -> Option<Dispersion> {
        let c = &self.config;
        let wander = self
            .fit
            .wander_sigma_m(now_ns, solution.impact_in_s)
            .powi(2);
        let uav_down_m = problem.uav_position_ned_m.z;
        let uncertainty = Uncertainty {
            // Where the line puts the target at the impact is off by what the UAV's position
            // wandered while the samples were located from it (see `wander`).
            target_position_cov_m2: fit.position_cov_m2
                + Matrix3::from_diagonal(&Vector3::new(wander, wander, 0.0)),
            target_velocity_cov_m2_s2: fit.velocity_cov_m2_s2,
            // The fitted acceleration, either way along it: the target may keep turning as it
            // did over the window, or turn back.
            target_acceleration_cov_m2_s4: fit.acceleration_ned_m_s2
                * fit.acceleration_ned_m_s2.transpose(),
            target_turn_rate_sigma_rad_s: fit
                .turn
                .drawn_sigma_rad_s(c.turn_rate_variance_inflation),
            target_turn_lever: fit.turn_lever,
            // The target was located from the height the fall is planned from: a UAV higher
            // than it is taken to be saw it further off along each line of sight, and those
            // lines turn as the UAV closes on it.
            target_height_lever: Lever {
                position_ned_m: per_height(
                    c,
                    uav_down_m,
                    fit.position_ned_m - problem.uav_position_ned_m,
                ),
                velocity_ned_m_s: per_height(
                    c,
                    uav_down_m,
                    fit.velocity_ned_m_s - problem.uav_velocity_ned_m_s,
                ),
            },
            // What the readings show of it, and what they cannot (an error they share).
            uav_velocity_sigma_m_s: c.uav_velocity_sigma_m_s.hypot(uav_v.sigma_m_s),
            height_sigma_m: c.height_sigma_m,
            drag_sigma_fraction: c.drag_sigma_fraction,
            wind_sigma_m_s: c.wind_sigma_m_s,
            latency_sigma_s: c.latency_sigma_s,
        };
        dispersion(
            &self.environment(),
            problem,
            solution.command_in_s,
            &uncertainty,
            c.dispersion_samples,
            seed,
        )
        .ok()
    }

    fn unhealthy(&self, inputs: &Inputs) -> bool {
        if self.config.required_services.is_empty() {
            return false;
        }
        let Some(health) = inputs.health else {
            return true;
        };
        let max_age = (self.config.max_health_age_s * 1e9) as u64;
        if inputs.now_ns.saturating_sub(health.header.stamp_ns) > max_age {
            return true;
        }
        self.config.required_services.iter().any(|name| {
            !health.services.iter().any(|s| {
                s.name.as_str() == name
                    && s.state == SupervisedState::Running
                    && s.reported == ServiceState::Running
            })
        })
    }

    /// A plan of nothing solved yet: every figure NaN until the step finds it.
    fn unsolved(&self, now_ns: u64) -> ReleasePlan {
        let mut plan = ReleasePlan {
            state: if self.released {
                PlannerState::Released
            } else {
                PlannerState::Idle
            },
            release_point_ned_m: [f64::NAN; 3],
            predicted_impact_ned_m: [f64::NAN; 3],
            predicted_miss_m: f64::NAN,
            time_to_release_s: f64::NAN,
            predicted_cep_m: f64::NAN,
            ..Default::default()
        };
        plan.header.stamp_ns = now_ns;
        plan
    }

    /// One planning step.
    pub fn step(&mut self, inputs: &Inputs, authorizer: &Authorizer) -> Decision {
        let c = &self.config;
        let mut plan = self.unsolved(inputs.now_ns);
        self.plans += 1;
        let fresh =
            |stamp: u64, max_s: f64| inputs.now_ns.saturating_sub(stamp) as f64 * 1e-9 <= max_s;
        let decision = |plan: ReleasePlan, guidance| Decision {
            plan,
            guidance,
            release: None,
            predicted: None,
        };
        let Some(uav) = inputs
            .uav
            .filter(|u| fresh(u.header.stamp_ns, c.max_state_age_s) && finite(u))
        else {
            plan.refusal = RefusalReason::AutopilotLinkLost;
            return decision(plan, None);
        };
        if self.takeover.holds(inputs.vehicle, authorizer) {
            if !self.released {
                plan.state = PlannerState::Refused;
            }
            plan.refusal = RefusalReason::PilotOverride;
            return decision(plan, None);
        }
        if self.released {
            // Done: stop where we are.
            let hold = GuidanceSetpoint {
                kind: SetpointKind::Velocity,
                yaw_rad: f64::NAN,
                ..Default::default()
            };
            return decision(plan, Some(hold));
        }
        let Some(track) = inputs.track.filter(|t| t.status != TrackStatus::Tentative) else {
            plan.refusal = RefusalReason::NoConfirmedTrack;
            return decision(plan, None);
        };
        plan.track_id = track.id;
        if track.status != TrackStatus::Confirmed || !fresh(track.last_update_ns, c.max_track_age_s)
        {
            plan.refusal = RefusalReason::TrackStale;
            return decision(plan, None);
        }
        self.fit.push(track, sight_per_height(c, track, uav));
        // A young track's velocity is not known well enough to steer, let alone release, by.
        let Some(fit) = self
            .fit
            .at(inputs.now_ns)
            .filter(|f| f.span_s >= c.min_track_age_s)
        else {
            plan.refusal = RefusalReason::TrackStale;
            return decision(plan, None);
        };
        let uav_v = self.uav_velocity.push(uav);
        let drift = self.wind_drift(uav, uav_v.velocity_ned_m_s);
        let guidance = approach(c, &mut self.repositioning, &fit, uav, drift);
        plan.state = PlannerState::Approaching;
        let problem = self.problem(&fit, uav, uav_v.velocity_ned_m_s, inputs.now_ns);
        let Some(solution) = self.solution(&problem, &mut plan) else {
            return decision(plan, Some(guidance));
        };
        // Falling back for a new pass, the vehicle brakes through every speed toward the
        // target, and one of them throws the payload onto it: not a release to make, with the
        // velocity changing by metres a second while the gripper opens.
        if self.repositioning {
            return decision(plan, Some(guidance));
        }
        // Only close to the release is the envelope's verdict needed (and the dispersion's
        // Monte Carlo worth its cost).
        // Half the 50 ms planning period: the release is sent within 25 ms of its time.
        let period_s = 0.025;
        if solution.command_in_s > 1.0 {
            return decision(plan, Some(guidance));
        }
        if fit.age_s < c.min_release_track_age_s {
            plan.state = PlannerState::Refused;
            plan.refusal = RefusalReason::TrackStale;
            return decision(plan, Some(guidance));
        }
        let predicted = self.predicted_dispersion(
            u64::from(track.id),
            inputs.now_ns,
            &fit,
            &uav_v,
            &problem,
            &solution,
        );
        plan.predicted_cep_m = predicted.map_or(f64::INFINITY, |d| d.cep50_m);
        let refusal =
            self.envelope_refusal(inputs, authorizer, track.id, &problem, &solution, predicted);
        if let Some(why) = refusal {
            plan.state = PlannerState::Refused;
            plan.refusal = why;
            return decision(plan, Some(guidance));
        }
        plan.state = PlannerState::Armed;
        if solution.command_in_s > period_s {
            return decision(plan, Some(guidance));
        }
        plan.state = PlannerState::Released;
        Decision {
            plan,
            guidance: Some(guidance),
            release: Some(self.release(inputs, authorizer, track.id, &solution)),
            predicted,
        }
    }

    /// Eq 3 for this pass, its answer in the plan; `None` when no release point is in reach
    /// (the plan then says how near the best one comes) or the problem has no answer.
    fn solution(
        &self,
        problem: &ReleaseProblem,
        plan: &mut ReleasePlan,
    ) -> Option<ReleaseSolution> {
        match solve(&self.environment(), problem) {
            Ok(solution) => {
                plan.release_point_ned_m = solution.release_point_ned_m.into();
                plan.predicted_impact_ned_m = solution.impact.position_ned_m.into();
                plan.predicted_miss_m = solution.miss_m;
                plan.time_to_release_s = solution.command_in_s;
                Some(solution)
            }
            Err(ReleaseError::OutOfReach {
                best_miss_m,
                best_command_in_s,
                ..
            }) => {
                plan.predicted_miss_m = best_miss_m;
                plan.time_to_release_s = best_command_in_s;
                None
            }
            Err(_) => {
                plan.refusal = RefusalReason::TrackStale;
                None
            }
        }
    }

    /// The safety envelope's verdict on a release now: the pipeline's health, the height and
    /// speed windows, the geofence, the predicted dispersion, and the operator's authorization.
    fn envelope_refusal(
        &self,
        inputs: &Inputs,
        authorizer: &Authorizer,
        track_id: u32,
        problem: &ReleaseProblem,
        solution: &ReleaseSolution,
        predicted: Option<Dispersion>,
    ) -> Option<RefusalReason> {
        let c = &self.config;
        let height = c.ground_down_m - problem.uav_position_ned_m.z;
        let speed = problem.uav_velocity_ned_m_s.xy().norm();
        let inside_window = |w: [f64; 2], v: f64| w[0] <= v && v <= w[1];
        if self.unhealthy(inputs) {
            Some(RefusalReason::UpstreamUnhealthy)
        } else if !inside_window(c.height_window_m, height) {
            Some(RefusalReason::HeightOutsideWindow)
        } else if !inside_window(c.speed_window_m_s, speed) {
            Some(RefusalReason::SpeedOutsideWindow)
        } else if !inside(&c.geofence_ned_m, solution.impact.position_ned_m.xy()) {
            Some(RefusalReason::ImpactOutsideGeofence)
        } else if predicted.is_none_or(|d| d.r95_m.is_nan() || d.r95_m > c.max_r95_m) {
            Some(RefusalReason::DispersionTooLarge)
        } else {
            authorizer.check(track_id, inputs.now_unix_ms).err()
        }
    }

    /// The one release command, under the authorization that allowed it.
    fn release(
        &mut self,
        inputs: &Inputs,
        authorizer: &Authorizer,
        track_id: u32,
        solution: &ReleaseSolution,
    ) -> ReleaseCommand {
        let nonce = authorizer
            .check(track_id, inputs.now_unix_ms)
            .map(|a| a.nonce)
            .unwrap_or_default();
        self.released = true;
        let mut release = ReleaseCommand {
            track_id,
            plan_seq: self.plans,
            predicted_miss_m: solution.miss_m,
            authorization_nonce: nonce,
            ..Default::default()
        };
        release.header.stamp_ns = inputs.now_ns;
        release
    }
}

#[cfg(test)]
mod tests;
