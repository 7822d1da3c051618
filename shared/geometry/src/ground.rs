//! Where a ray meets the ground (paper eq 8's `H / dP_z` scaling is the flat case).

use nalgebra::{Unit, Vector3};
use serde::{Deserialize, Serialize};

/// Terrain heights on a regular north/east grid, as NED down coordinates of the ground.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeightGrid {
    pub origin_north_m: f64,
    pub origin_east_m: f64,
    pub spacing_m: f64,
    /// Rows of constant north, from `origin_north_m` northwards; columns eastwards.
    pub down_m: Vec<Vec<f64>>,
}

impl HeightGrid {
    /// Bilinear interpolation; `None` off the grid (or on a ragged or degenerate one).
    pub fn down_at(&self, north: f64, east: f64) -> Option<f64> {
        let rows = self.down_m.len();
        let cols = self.down_m.first()?.len();
        if rows < 2 || cols < 2 {
            return None;
        }
        let i = (north - self.origin_north_m) / self.spacing_m;
        let j = (east - self.origin_east_m) / self.spacing_m;
        if !(0.0..=(rows - 1) as f64).contains(&i) || !(0.0..=(cols - 1) as f64).contains(&j) {
            return None;
        }
        // The last row and column interpolate from the cell before them.
        let (i0, j0) = (
            (i.floor() as usize).min(rows - 2),
            (j.floor() as usize).min(cols - 2),
        );
        let (fi, fj) = (i - i0 as f64, j - j0 as f64);
        let at = |k: usize, l: usize| self.down_m[k].get(l).copied();
        let (a, b) = (at(i0, j0)?, at(i0, j0 + 1)?);
        let (c, d) = (at(i0 + 1, j0)?, at(i0 + 1, j0 + 1)?);
        Some(a * (1.0 - fi) * (1.0 - fj) + b * (1.0 - fi) * fj + c * fi * (1.0 - fj) + d * fi * fj)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum Ground {
    /// Flat ground at this NED down coordinate (the default, and the paper's).
    Flat { down_m: f64 },
    /// Terrain from a grid, found by marching along the ray.
    Grid {
        grid: HeightGrid,
        step_m: f64,
        max_range_m: f64,
    },
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GroundError {
    #[error("the line of sight is {elevation_deg:.2} deg below the horizon, less than the {margin_deg:.2} deg margin: it would meet the ground too far away, or never")]
    NearHorizon { elevation_deg: f64, margin_deg: f64 },
    #[error("the camera is not above the ground ({above_m:.2} m)")]
    NotAbove { above_m: f64 },
    #[error("the line of sight leaves the terrain grid before it meets the ground")]
    OffGrid,
    #[error("invalid terrain grid: {0}")]
    BadGrid(String),
}

/// Below this a ray is as good as horizontal: its intersection distance would be meaningless.
const MIN_DEPRESSION_RAD: f64 = 1e-3;

impl Ground {
    /// The ground's down coordinate below a point, if known there.
    pub fn down_below(&self, point: &Vector3<f64>) -> Option<f64> {
        match self {
            Ground::Flat { down_m } => Some(*down_m),
            Ground::Grid { grid, .. } => grid.down_at(point.x, point.y),
        }
    }

    /// The point where the ray from `origin` along `direction` meets the ground, refusing rays
    /// less than `margin_rad` below the horizon.
    pub fn intersect(
        &self,
        origin: &Vector3<f64>,
        direction: &Unit<Vector3<f64>>,
        margin_rad: f64,
    ) -> Result<Vector3<f64>, GroundError> {
        let depression = direction.z.clamp(-1.0, 1.0).asin();
        // Whatever the configured margin, a ray must point down to meet the ground at all.
        if depression.is_nan() || depression < margin_rad.max(MIN_DEPRESSION_RAD) {
            return Err(GroundError::NearHorizon {
                elevation_deg: depression.to_degrees(),
                margin_deg: margin_rad.to_degrees(),
            });
        }
        match self {
            Ground::Flat { down_m } => {
                let above = down_m - origin.z;
                if above <= 0.0 {
                    return Err(GroundError::NotAbove { above_m: above });
                }
                // Eq 8: scale the ray so that its down component spans the height.
                Ok(origin + direction.into_inner() * (above / direction.z))
            }
            Ground::Grid {
                grid,
                step_m,
                max_range_m,
            } => {
                if !(*step_m > 0.0 && max_range_m.is_finite()) {
                    return Err(GroundError::BadGrid(format!(
                        "step_m {step_m} must be positive and max_range_m finite"
                    )));
                }
                let above = |r: f64| {
                    let p = origin + direction.into_inner() * r;
                    grid.down_at(p.x, p.y).map(|down| down - p.z)
                };
                let first = above(0.0).ok_or(GroundError::OffGrid)?;
                if first <= 0.0 {
                    return Err(GroundError::NotAbove { above_m: first });
                }
                let mut r = 0.0;
                while r < *max_range_m {
                    let next = r + step_m;
                    if above(next).ok_or(GroundError::OffGrid)? <= 0.0 {
                        let (mut lo, mut hi) = (r, next);
                        while hi - lo > 1e-9 {
                            let mid = 0.5 * (lo + hi);
                            if above(mid).ok_or(GroundError::OffGrid)? > 0.0 {
                                lo = mid
                            } else {
                                hi = mid
                            }
                        }
                        return Ok(origin + direction.into_inner() * hi);
                    }
                    r = next;
                }
                Err(GroundError::OffGrid)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_ground_is_met_at_height_over_the_down_component() {
        let d = Unit::new_normalize(Vector3::new(1.0, 0.0, 1.0));
        let p = Ground::Flat { down_m: 0.0 }
            .intersect(&Vector3::new(0.0, 0.0, -20.0), &d, 0.05)
            .unwrap();
        assert!((p - Vector3::new(20.0, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn an_upward_ray_is_refused_even_with_a_negative_margin() {
        let up = Unit::new_normalize(Vector3::new(1.0, 0.0, -0.2));
        let err = Ground::Flat { down_m: 0.0 }
            .intersect(&Vector3::new(0.0, 0.0, -20.0), &up, -0.5)
            .unwrap_err();
        assert!(matches!(err, GroundError::NearHorizon { .. }));
    }

    #[test]
    fn a_ray_near_the_horizon_is_refused_with_its_angle() {
        let d = Unit::new_normalize(Vector3::new(1.0, 0.0, 0.01));
        let err = Ground::Flat { down_m: 0.0 }
            .intersect(&Vector3::new(0.0, 0.0, -20.0), &d, 2f64.to_radians())
            .unwrap_err();
        assert!(matches!(err, GroundError::NearHorizon { .. }));
        assert!(err.to_string().contains("0.57 deg"), "{err}");
    }

    #[test]
    fn a_flat_grid_gives_the_flat_answer_and_a_slope_is_met_where_it_rises() {
        let flat = HeightGrid {
            origin_north_m: -100.0,
            origin_east_m: -100.0,
            spacing_m: 10.0,
            down_m: vec![vec![0.0; 21]; 21],
        };
        let origin = Vector3::new(0.0, 0.0, -20.0);
        let d = Unit::new_normalize(Vector3::new(1.0, 0.5, 1.0));
        let on_grid = Ground::Grid {
            grid: flat,
            step_m: 1.0,
            max_range_m: 500.0,
        }
        .intersect(&origin, &d, 0.05)
        .unwrap();
        let on_plane = Ground::Flat { down_m: 0.0 }
            .intersect(&origin, &d, 0.05)
            .unwrap();
        assert!((on_grid - on_plane).norm() < 1e-6);
        // Ground rising 0.5 m per metre northward (down decreasing): met at x with
        // -20 + x = -0.5 x, so x = 40/3.
        let slope = HeightGrid {
            origin_north_m: -100.0,
            origin_east_m: -100.0,
            spacing_m: 10.0,
            down_m: (0..21)
                .map(|i| vec![-0.5 * (-100.0 + 10.0 * i as f64); 21])
                .collect(),
        };
        let forward = Unit::new_normalize(Vector3::new(1.0, 0.0, 1.0));
        let hit = Ground::Grid {
            grid: slope,
            step_m: 0.5,
            max_range_m: 500.0,
        }
        .intersect(&origin, &forward, 0.05)
        .unwrap();
        assert!((hit.x - 40.0 / 3.0).abs() < 1e-6, "{hit}");
    }
}
