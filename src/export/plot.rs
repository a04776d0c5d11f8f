//! SVG plots with plotters: energy and actuation torque along the deployment, the design
//! optimisation's convergence, histograms of target deviation and von Mises stress. Each returns the SVG text; the caller writes it.

use super::ExportError;

type Result<T> = std::result::Result<T, ExportError>;
use plotters::prelude::*;

const SIZE: (u32, u32) = (720, 420);

fn plot_err<E: std::fmt::Debug>(e: E) -> ExportError {
    ExportError::Plot(format!("{e:?}"))
}

/// A range around `values` with a little headroom; a flat or empty set gets a unit range.
fn padded_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        0.5 * lo.abs().max(1.0)
    };
    (lo - pad, hi + pad)
}

/// Energy (top) and actuation torque ∂E/∂ᾱ (bottom) against the mean opening angle
/// (degrees) at the end of every continuation step.
pub fn deployment_plot(
    title: &str,
    angle_deg: &[f64],
    energy: &[f64],
    torque: &[f64],
    energy_unit: &str,
) -> Result<String> {
    two_panel_plot(
        title,
        angle_deg,
        "mean opening angle (°)",
        [
            (energy, format!("energy ({energy_unit})"), BLUE),
            (torque, format!("torque dE/dα ({energy_unit}/rad)"), RED),
        ],
    )
}

/// The design optimisation's convergence: the objective J (top) and the target fit, the largest
/// distance to the target in % of the initial one (bottom), per outer iteration.
pub fn convergence_plot(
    title: &str,
    iteration: &[f64],
    objective: &[f64],
    target_fit_percent: &[f64],
) -> Result<String> {
    two_panel_plot(
        title,
        iteration,
        "outer iteration",
        [
            (objective, "objective J".to_string(), BLUE),
            (
                target_fit_percent,
                "Tgt. Fit. (% of initial)".to_string(),
                RED,
            ),
        ],
    )
}

/// The planarisation's convergence (paper Fig. 14, bottom row): the mean segment-length
/// deviation between the flat and the surface polylines (top) and the residual force norm of the
/// surface joints (bottom), per iteration.
pub fn flatten_plot(
    title: &str,
    iteration: &[f64],
    length_error_percent: &[f64],
    residual_force: &[f64],
) -> Result<String> {
    two_panel_plot(
        title,
        iteration,
        "planarisation iteration",
        [
            (
                length_error_percent,
                "mean length deviation (%)".to_string(),
                BLUE,
            ),
            (residual_force, "residual force ‖r‖".to_string(), RED),
        ],
    )
}

/// Two series over the same x values, one panel each, lines with point markers.
fn two_panel_plot(
    title: &str,
    x_values: &[f64],
    x_label: &str,
    panels: [(&[f64], String, RGBColor); 2],
) -> Result<String> {
    if x_values.is_empty() || panels.iter().any(|(v, _, _)| v.len() != x_values.len()) {
        return Err(ExportError::Plot(format!(
            "{title}: series of different lengths or empty"
        )));
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (SIZE.0, 2 * SIZE.1 - 60)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let root = root.titled(title, ("sans-serif", 20)).map_err(plot_err)?;
        let (top, bottom) = root.split_vertically(SIZE.1 - 40);
        let x = padded_range(x_values.iter().copied());
        for (area, (values, label, colour)) in [&top, &bottom].into_iter().zip(panels) {
            let y = padded_range(values.iter().copied());
            let mut chart = ChartBuilder::on(area)
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d(x.0..x.1, y.0..y.1)
                .map_err(plot_err)?;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(label)
                .draw()
                .map_err(plot_err)?;
            let points: Vec<(f64, f64)> = x_values
                .iter()
                .copied()
                .zip(values.iter().copied())
                .filter(|(_, v)| v.is_finite())
                .collect();
            chart
                .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))
                .map_err(plot_err)?;
            chart
                .draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(plot_err)?;
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

/// Bin counts of `values` over `[lo, hi]` in `bins` equal bins (the maximum lands in the last).
pub fn bin_counts(values: &[f64], lo: f64, hi: f64, bins: usize) -> Vec<usize> {
    let mut counts = vec![0; bins];
    let width = (hi - lo) / bins as f64;
    for &v in values.iter().filter(|v| v.is_finite()) {
        let k = if width > 0.0 {
            (((v - lo) / width).floor().max(0.0) as usize).min(bins - 1)
        } else {
            0
        };
        counts[k] += 1;
    }
    counts
}

/// A histogram of `values` in `bins` equal bins between their minimum and maximum.
pub fn histogram_plot(title: &str, values: &[f64], bins: usize, x_label: &str) -> Result<String> {
    if values.is_empty() || bins == 0 {
        return Err(ExportError::Plot("no values for the histogram".into()));
    }
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let hi = if hi > lo { hi } else { lo + 1.0 };
    let counts = bin_counts(values, lo, hi, bins);
    let top = *counts.iter().max().unwrap_or(&1) as f64;
    let width = (hi - lo) / bins as f64;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(lo..hi, 0.0..top * 1.08)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(format!("count (of {})", values.len()))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .draw()
            .map_err(plot_err)?;
        chart
            .draw_series(counts.iter().enumerate().map(|(k, &c)| {
                let x0 = lo + k as f64 * width;
                Rectangle::new([(x0, 0.0), (x0 + width, c as f64)], BLUE.mix(0.6).filled())
            }))
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_cover_every_value() {
        let v = [0.0, 0.1, 0.5, 0.99, 1.0];
        assert_eq!(bin_counts(&v, 0.0, 1.0, 2), vec![2, 3]);
        assert_eq!(bin_counts(&[2.0, 2.0], 2.0, 2.0, 3), vec![2, 0, 0]);
    }

    /// The plots are well-formed SVG with the axis labels and one bar per bin.
    #[test]
    fn plots_are_svg() {
        let angles = [10.0, 20.0, 30.0];
        let svg =
            deployment_plot("t", &angles, &[0.0, 1.0, 4.0], &[0.1, 0.2, 0.3], "N·cm").unwrap();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        assert_eq!(doc.root_element().tag_name().name(), "svg");
        assert!(svg.contains("mean opening angle"));
        let values: Vec<f64> = (0..100).map(|i| (i as f64).sqrt()).collect();
        let svg = histogram_plot("h", &values, 20, "von Mises (MPa)").unwrap();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let bars = doc
            .descendants()
            .filter(|n| n.has_tag_name("rect") && n.attribute("fill") == Some("#0000FF"))
            .count();
        assert_eq!(bars, 20, "{svg}");
        assert!(histogram_plot("h", &[], 10, "x").is_err());
    }
}
