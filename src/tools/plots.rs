//! The paper's Fig. 4 (relative vx error vs bump angle) and Fig. 5 (sensitivity vs γx2),
//! computed by the crate's own physics and drawn with plotters as PNG and SVG.
//!
//! The data functions are pure ([`fig4_series`], [`fig5_series`]); [`write_figures`] renders.

use crate::physics::geometry::{Attitude, Geometry};
use crate::physics::solve::{relative_error_eq19, simulated_relative_error, SolveError};
use nalgebra::Vector3;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Errors while drawing figures.
#[derive(Debug, Error)]
pub enum PlotError {
    /// The output folder could not be created.
    #[error("cannot create plot folder {}", path.display())]
    Folder {
        /// The folder.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// plotters failed to draw or write a file.
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The file.
        path: PathBuf,
        /// plotters' message.
        message: String,
    },
    /// The physics failed (e.g. a non-Janus geometry for Fig. 4).
    #[error(transparent)]
    Solve(#[from] SolveError),
}

/// One curve of Fig. 4: heave speed and points `(β°, eq. 19 %, simulated %)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Fig4Curve {
    /// Upward heave speed (m/s) as the paper labels it (body vz = −this).
    pub heave_up_mps: f64,
    /// `(bump angle deg, eq. 19 relative error %, full-simulation relative error %)`.
    pub points: Vec<(f64, f64, f64)>,
}

/// Fig. 4 data: vx = 15 m/s, β = 0…15° in 0.5° steps, upward heave 0, 0.2, 0.4, 0.6 m/s.
pub fn fig4_series(geometry: &Geometry) -> Result<Vec<Fig4Curve>, SolveError> {
    let vx = 15.0;
    [0.0, 0.2, 0.4, 0.6]
        .into_iter()
        .map(|up| {
            let points = (0..=30)
                .map(|i| {
                    let beta = i as f64 * 0.5;
                    let att = Attitude::from_degrees(beta, 0.0);
                    let eq19 = relative_error_eq19(vx, -up, att.pitch_rad) * 100.0;
                    let sim = simulated_relative_error(geometry, Vector3::new(vx, 0.0, -up), &att)?
                        * 100.0;
                    Ok((beta, eq19, sim))
                })
                .collect::<Result<Vec<_>, SolveError>>()?;
            Ok(Fig4Curve {
                heave_up_mps: up,
                points,
            })
        })
        .collect()
}

/// Fig. 5 data: `(γx2°, S in kHz per cm/s)` for γx2 = 40…80° at wavelength `wavelength_m`.
pub fn fig5_series(wavelength_m: f64) -> Vec<(f64, f64)> {
    (0..=80)
        .map(|i| {
            let g = 40.0 + i as f64 * 0.5;
            (g, 4.0 * g.to_radians().cos() / wavelength_m * 0.01 / 1000.0)
        })
        .collect()
}

fn draw_err(path: &Path) -> impl Fn(String) -> PlotError + '_ {
    move |message| PlotError::Draw {
        path: path.to_path_buf(),
        message,
    }
}

fn draw_fig4<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    curves: &[Fig4Curve],
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let ymax = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.2))
        .fold(0.0f64, f64::max)
        * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Fig. 4: vx error vs bump angle, vx = 15 m/s (lines: simulation, circles: eq. 19)",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..15.0, 0.0..ymax.max(0.1))
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("bump angle β (deg)")
        .y_desc("relative error (%)")
        .draw()
        .map_err(|e| e.to_string())?;
    for (i, c) in curves.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(
                c.points.iter().map(|p| (p.0, p.2)),
                color.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label(format!("heave {:.1} m/s (simulated)", c.heave_up_mps))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        chart
            .draw_series(
                c.points
                    .iter()
                    .step_by(3)
                    .map(|p| Circle::new((p.0, p.1), 3, color)),
            )
            .map_err(|e| e.to_string())?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}

fn draw_fig5<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    points: &[(f64, f64)],
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let ymax = points.iter().map(|p| p.1).fold(0.0f64, f64::max) * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Fig. 5: sensitivity S = 4 cos γx2 / λ (λ = 1550 nm)",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(40.0..80.0, 0.0..ymax)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("γx2 (deg)")
        .y_desc("S (kHz per cm/s)")
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(LineSeries::new(
            points.iter().copied(),
            BLUE.stroke_width(2),
        ))
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}

/// Write `fig4.png`, `fig4.svg`, `fig5.png`, `fig5.svg` into `dir`; returns the paths.
pub fn write_figures(dir: &Path, geometry: &Geometry) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|source| PlotError::Folder {
        path: dir.to_path_buf(),
        source,
    })?;
    let curves = fig4_series(geometry)?;
    let fig5 = fig5_series(geometry.wavelength_m());
    let size = (800, 560);
    let mut written = Vec::new();
    let p = dir.join("fig4.png");
    draw_fig4(BitMapBackend::new(&p, size).into_drawing_area(), &curves).map_err(draw_err(&p))?;
    written.push(p);
    let p = dir.join("fig4.svg");
    draw_fig4(SVGBackend::new(&p, size).into_drawing_area(), &curves).map_err(draw_err(&p))?;
    written.push(p);
    let p = dir.join("fig5.png");
    draw_fig5(BitMapBackend::new(&p, size).into_drawing_area(), &fig5).map_err(draw_err(&p))?;
    written.push(p);
    let p = dir.join("fig5.svg");
    draw_fig5(SVGBackend::new(&p, size).into_drawing_area(), &fig5).map_err(draw_err(&p))?;
    written.push(p);
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::geometry::GeometryConfig;

    #[test]
    fn fig4_simulation_agrees_with_eq19_on_the_whole_grid() {
        let g = GeometryConfig::default().build().unwrap();
        let curves = fig4_series(&g).unwrap();
        assert_eq!(curves.len(), 4);
        for c in &curves {
            for &(beta, eq19, sim) in &c.points {
                // eq. 17 with the true β is exact, so eq. 19 and simulation agree to round-off
                // (1e-10 percentage points on values up to 1 %).
                assert!(
                    (eq19 - sim).abs() < 1e-10,
                    "β {beta} heave {}",
                    c.heave_up_mps
                );
            }
        }
        // Zero heave → zero error at every β; error grows with β and with heave.
        assert!(curves[0].points.iter().all(|p| p.2.abs() < 1e-12));
        let at10 = |c: &Fig4Curve| c.points[20].2;
        assert!(at10(&curves[1]) < at10(&curves[2]) && at10(&curves[2]) < at10(&curves[3]));
        // The paper's example point: 0.2351 % at heave 0.2, β = 10° (±0.00005 % print rounding).
        assert!((at10(&curves[1]) - 0.2351).abs() < 0.00005);
    }

    #[test]
    fn fig5_is_the_paper_formula() {
        let s = fig5_series(1550e-9);
        let at66 = s.iter().find(|p| p.0 == 66.0).unwrap().1;
        // 4 cos 66° / 1550 nm = 1.0496 MHz/(m/s) = 10.496 kHz/(cm/s); ±0.001 rounding.
        assert!((at66 - 10.496).abs() < 0.001, "{at66}");
        assert!(s.windows(2).all(|w| w[1].1 < w[0].1), "S falls as γ grows");
    }

    #[test]
    fn figures_are_written() {
        let g = GeometryConfig::default().build().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let files = write_figures(dir.path(), &g).unwrap();
        assert_eq!(files.len(), 4);
        for f in files {
            let len = std::fs::metadata(&f).unwrap().len();
            assert!(len > 1000, "{} is only {len} bytes", f.display());
        }
    }
}
