//! Figures: vertically stacked panels sharing the time axis, written as PNG (and SVG).
//! plotters without its default features and with a font shipped in the repository, so no
//! system library is needed.

use anyhow::{anyhow, Context, Result};
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::Path;

static FONT: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");

/// Registers the shipped font once.
pub fn init_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One line of a panel.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    pub dashed: bool,
}

/// A panel: y label, its lines, and horizontal limit lines (value, label).
pub struct Panel {
    pub y_label: String,
    pub series: Vec<Series>,
    pub limits: Vec<(f64, String)>,
}

impl Panel {
    /// An empty panel with its y-axis label (quantity and unit).
    pub fn new(y_label: &str) -> Self {
        Panel {
            y_label: y_label.to_string(),
            series: vec![],
            limits: vec![],
        }
    }
}

/// One colour and dash per protocol (controller label and variant), the same in every figure:
/// CCCV green (6 A dashed, 15 A brown), PID blue, MPC red, MPC-RTI orange, their variants
/// in lighter or dashed kin.
pub fn protocol_style(label: &str, variant: &str) -> (RGBColor, bool) {
    match (label, variant) {
        ("CCCV-6A", _) => (COLORS[2], true),
        ("CCCV-15A", _) => (COLORS[5], false),
        ("PID", "") => (COLORS[0], false),
        ("PID", _) => (COLORS[7], false),
        ("MPC", "") => (COLORS[1], false),
        ("MPC", "separator45mV") => (COLORS[1], true),
        ("MPC", _) => (COLORS[3], false),
        ("MPC-RTI", _) => (COLORS[4], false),
        _ => (COLORS[6], false),
    }
}

/// Where a panel's legend goes: the lower right, unless the lines end there (the right
/// quarter of the x range mostly in the lower half: a falling capacity, a rising loss's
/// start), then the upper right.
fn legend_corner(p: &Panel, x0: f64, x1: f64, y0: f64, y1: f64) -> SeriesLabelPosition {
    let (xr, ymid) = (x1 - 0.25 * (x1 - x0), 0.5 * (y0 + y1));
    let (mut low, mut all) = (0usize, 0usize);
    for s in &p.series {
        for &(x, y) in &s.points {
            if x >= xr && y.is_finite() {
                all += 1;
                low += (y < ymid) as usize;
            }
        }
    }
    if all > 0 && 2 * low > all {
        SeriesLabelPosition::UpperRight
    } else {
        SeriesLabelPosition::LowerRight
    }
}

pub const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// Writes the figure to `stem.png` and `stem.svg`.
pub fn figure(stem: &Path, title: &str, x_label: &str, panels: &[Panel], svg: bool) -> Result<()> {
    init_font();
    let h = 260 * panels.len() as u32 + 60;
    let png = stem.with_extension("png");
    let draw_png = || -> Result<()> {
        let root = BitMapBackend::new(&png, (1000, h)).into_drawing_area();
        draw(&root, title, x_label, panels)?;
        root.present().map_err(|e| anyhow!("{e}"))
    };
    draw_png().with_context(|| format!("writing {}", png.display()))?;
    if svg {
        let p = stem.with_extension("svg");
        let draw_svg = || -> Result<()> {
            let root = SVGBackend::new(&p, (1000, h)).into_drawing_area();
            draw(&root, title, x_label, panels)?;
            root.present().map_err(|e| anyhow!("{e}"))
        };
        draw_svg().with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

/// Most points a series is drawn with: a figure is 1000 px wide, and a two-day run at 1 s
/// (172 800 records per series) would otherwise make SVGs of hundreds of megabytes.
const MAX_POINTS: usize = 4000;

/// A tick's label on an axis spanning `span`: rounded to a millionth of the span (plotters'
/// default prints a tick at round-off below zero as "-0.0", and 16 as "16.0"), with as many
/// decimals as the span needs and no trailing zeros (0.3, 16, 2.8e-7 as 0.00000028).
fn tick(v: f64, span: f64) -> String {
    let span = if span.is_finite() && span > 0.0 {
        span
    } else {
        1.0
    };
    let decimals = (6 - span.log10().floor() as i32).clamp(0, 15) as usize;
    let res = 10f64.powi(-(decimals as i32));
    let r = (v / res).round() * res;
    let t = format!("{r:.decimals$}");
    let t = if t.contains('.') {
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        t
    };
    if t == "-0" {
        "0".into()
    } else {
        t
    }
}

/// At most `max` points of `pts` that keep its envelope: in each of `max / 2` buckets of
/// consecutive points, the lowest and the highest in their order (a spike survives).
fn decimate(pts: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if pts.len() <= max {
        return pts.to_vec();
    }
    let buckets = max / 2;
    let size = pts.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(max + 1);
    for chunk in pts.chunks(size) {
        let lo = chunk
            .iter()
            .enumerate()
            .min_by(|a, b| a.1 .1.total_cmp(&b.1 .1));
        let hi = chunk
            .iter()
            .enumerate()
            .max_by(|a, b| a.1 .1.total_cmp(&b.1 .1));
        if let (Some((il, l)), Some((ih, h))) = (lo, hi) {
            if il <= ih {
                out.extend([*l, *h]);
            } else {
                out.extend([*h, *l]);
            }
        }
    }
    if let Some(last) = pts.last() {
        out.push(*last);
    }
    out
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    x_label: &str,
    panels: &[Panel],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow!("{e:?}"))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| anyhow!("{e:?}"))?;
    let areas = root.split_evenly((panels.len(), 1));
    let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in panels {
        for s in &p.series {
            for &(x, _) in &s.points {
                x0 = x0.min(x);
                x1 = x1.max(x);
            }
        }
    }
    if !(x0.is_finite() && x1.is_finite()) {
        (x0, x1) = (0.0, 1.0);
    }
    if x1.partial_cmp(&x0) != Some(std::cmp::Ordering::Greater) {
        x1 = x0 + 1.0;
    }
    for (k, (area, p)) in areas.iter().zip(panels).enumerate() {
        let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
        for s in &p.series {
            for &(_, y) in &s.points {
                if y.is_finite() {
                    y0 = y0.min(y);
                    y1 = y1.max(y);
                }
            }
        }
        for (l, _) in &p.limits {
            y0 = y0.min(*l);
            y1 = y1.max(*l);
        }
        if !(y0.is_finite() && y1.is_finite()) {
            // a panel with nothing to draw (an infinite range would never end the axis)
            (y0, y1) = (0.0, 1.0);
        }
        if y1.partial_cmp(&y0) != Some(std::cmp::Ordering::Greater) {
            y0 -= 0.5;
            y1 += 0.5;
        }
        let pad = 0.06 * (y1 - y0);
        let last = k + 1 == panels.len();
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .x_label_area_size(if last { 40 } else { 22 })
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
            .map_err(|e| anyhow!("{e:?}"))?;
        let x_tick = |v: &f64| tick(*v, x1 - x0);
        let y_tick = |v: &f64| tick(*v, y1 - y0 + 2.0 * pad);
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(p.y_label.as_str())
            .light_line_style(RGBColor(235, 235, 235))
            .x_label_formatter(&x_tick)
            .y_label_formatter(&y_tick);
        if last {
            mesh.x_desc(x_label);
        }
        mesh.draw().map_err(|e| anyhow!("{e:?}"))?;
        draw_limits(&mut chart, &p.limits, x0, x1)?;
        for s in &p.series {
            let c = s.color;
            let finite: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|p| p.1.is_finite())
                .collect();
            let pts = decimate(&finite, MAX_POINTS);
            let anno = if s.dashed {
                chart
                    .draw_series(DashedLineSeries::new(pts, 8, 5, c.stroke_width(2)))
                    .map_err(|e| anyhow!("{e:?}"))?
            } else if pts.len() == 1 {
                // a single point has no segment to draw: a dot
                chart
                    .draw_series(std::iter::once(Circle::new(pts[0], 3, c.filled())))
                    .map_err(|e| anyhow!("{e:?}"))?
            } else {
                // one path element per segment: a wide polyline is drawn with mitred joins,
                // and at the sharp turns of a chattering trace (15 A ↔ 0 A every second) the
                // miters reach far outside the panel, into the ones above and the title
                chart
                    .draw_series(
                        pts.windows(2)
                            .map(|w| PathElement::new(vec![w[0], w[1]], c.stroke_width(2))),
                    )
                    .map_err(|e| anyhow!("{e:?}"))?
            };
            if !s.label.is_empty() {
                // the swatch drawn as the line is: dashed for a dashed series
                let a = anno.label(s.label.clone());
                if s.dashed {
                    a.legend(move |(x, y)| {
                        DashedPathElement::new(vec![(x, y), (x + 18, y)], 5, 3, c.stroke_width(2))
                    });
                } else {
                    a.legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                    });
                }
            }
        }
        if p.series.iter().any(|s| !s.label.is_empty()) || !p.limits.is_empty() {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(200, 200, 200))
                .label_font(("sans-serif", 13))
                .position(legend_corner(p, x0, x1, y0, y1))
                .draw()
                .map_err(|e| anyhow!("{e:?}"))?;
        }
    }
    Ok(())
}

/// A grouped bar chart on a log₁₀ axis (charge times in minutes beside compute times that
/// differ by 10⁴): `series` = (label, one value per category, colour). Values are annotated.
pub fn bar_chart(
    stem: &Path,
    title: &str,
    y_label: &str,
    categories: &[String],
    series: &[(String, Vec<f64>, RGBColor)],
) -> Result<()> {
    init_font();
    let png = stem.with_extension("png");
    let draw_png = || -> Result<()> {
        let root = BitMapBackend::new(&png, (1000, 520)).into_drawing_area();
        draw_bars(&root, title, y_label, categories, series)?;
        root.present().map_err(|e| anyhow!("{e}"))
    };
    draw_png().with_context(|| format!("writing {}", png.display()))?;
    let svg = stem.with_extension("svg");
    let draw_svg = || -> Result<()> {
        let root = SVGBackend::new(&svg, (1000, 520)).into_drawing_area();
        draw_bars(&root, title, y_label, categories, series)?;
        root.present().map_err(|e| anyhow!("{e}"))
    };
    draw_svg().with_context(|| format!("writing {}", svg.display()))
}

fn draw_bars<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    y_label: &str,
    categories: &[String],
    series: &[(String, Vec<f64>, RGBColor)],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow!("{e:?}"))?;
    let vals: Vec<f64> = series
        .iter()
        .flat_map(|s| s.1.iter().copied())
        .filter(|v| *v > 0.0 && v.is_finite())
        .collect();
    let lo = vals.iter().cloned().fold(f64::INFINITY, f64::min).max(1e-9) / 3.0;
    let hi = vals.iter().cloned().fold(0.0, f64::max).max(lo * 10.0) * 3.0;
    let nc = categories.len() as f64;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..nc, (lo..hi).log_scale())
        .map_err(|e| anyhow!("{e:?}"))?;
    let cats = categories.to_vec();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(categories.len() * 2 + 1)
        .x_label_formatter(&move |x| {
            let k = x.floor() as usize;
            if (x - k as f64 - 0.5).abs() < 0.26 && k < cats.len() {
                cats[k].clone()
            } else {
                String::new()
            }
        })
        .y_desc(y_label)
        .y_label_formatter(&|v| {
            if *v >= 1.0 {
                format!("{v:.0}")
            } else {
                format!("{v:.0e}")
            }
        })
        .draw()
        .map_err(|e| anyhow!("{e:?}"))?;
    let ns = series.len() as f64;
    let w = 0.8 / ns;
    for (j, (label, v, c)) in series.iter().enumerate() {
        let c = *c;
        let bars: Vec<_> = v
            .iter()
            .enumerate()
            .filter(|(_, y)| **y > 0.0 && y.is_finite())
            .map(|(k, y)| {
                let x0 = k as f64 + 0.1 + j as f64 * w;
                Rectangle::new([(x0, lo), (x0 + w * 0.92, *y)], c.filled())
            })
            .collect();
        chart
            .draw_series(bars)
            .map_err(|e| anyhow!("{e:?}"))?
            .label(label.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.filled()));
        let texts: Vec<_> = v
            .iter()
            .enumerate()
            .filter(|(_, y)| **y > 0.0 && y.is_finite())
            .map(|(k, y)| {
                let x0 = k as f64 + 0.1 + j as f64 * w;
                Text::new(
                    if *y >= 1.0 {
                        format!("{y:.2}")
                    } else {
                        format!("{y:.1e}")
                    },
                    (x0, *y * 1.15),
                    ("sans-serif", 12),
                )
            })
            .collect();
        chart.draw_series(texts).map_err(|e| anyhow!("{e:?}"))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(200, 200, 200))
        .label_font(("sans-serif", 13))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| anyhow!("{e:?}"))?;
    Ok(())
}

/// Scatter plots side by side, one per (x label, panel): each series a cloud of dots in its
/// colour, the panel's limits as dashed horizontal lines. PNG and SVG.
pub fn scatter(stem: &Path, title: &str, panels: &[(String, Panel)]) -> Result<()> {
    init_font();
    let size = (520 * panels.len() as u32, 480);
    let png = stem.with_extension("png");
    let draw_png = || -> Result<()> {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        draw_scatter(&root, title, panels)?;
        root.present().map_err(|e| anyhow!("{e}"))
    };
    draw_png().with_context(|| format!("writing {}", png.display()))?;
    let svg = stem.with_extension("svg");
    let draw_svg = || -> Result<()> {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        draw_scatter(&root, title, panels)?;
        root.present().map_err(|e| anyhow!("{e}"))
    };
    draw_svg().with_context(|| format!("writing {}", svg.display()))
}

/// The finite range of values `v` (and `extra`), padded by 6 %; (0, 1) when there are none.
fn padded_range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite()) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    if hi <= lo {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = 0.06 * (hi - lo);
    (lo - pad, hi + pad)
}

/// The panel's limits as grey dashed lines across [x0, x1], each in the legend with a dashed
/// swatch (the time-series panels and the scatters both).
fn draw_limits<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    limits: &[(f64, String)],
    x0: f64,
    x1: f64,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    for (l, name) in limits {
        let c = RGBColor(90, 90, 90);
        chart
            .draw_series(DashedLineSeries::new(
                vec![(x0, *l), (x1, *l)],
                6,
                4,
                c.stroke_width(1),
            ))
            .map_err(|e| anyhow!("{e:?}"))?
            .label(name.clone())
            .legend(move |(x, y)| {
                DashedPathElement::new(vec![(x, y), (x + 18, y)], 4, 3, c.stroke_width(1))
            });
    }
    Ok(())
}

fn draw_scatter<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    panels: &[(String, Panel)],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow!("{e:?}"))?;
    let root = root
        .titled(title, ("sans-serif", 20))
        .map_err(|e| anyhow!("{e:?}"))?;
    for (area, (x_label, p)) in root.split_evenly((1, panels.len())).iter().zip(panels) {
        let pts = || p.series.iter().flat_map(|s| s.points.iter().copied());
        let (x0, x1) = padded_range(pts().map(|q| q.0));
        let (y0, y1) = padded_range(pts().map(|q| q.1).chain(p.limits.iter().map(|l| l.0)));
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| anyhow!("{e:?}"))?;
        chart
            .configure_mesh()
            .x_desc(x_label.as_str())
            .y_desc(p.y_label.as_str())
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| anyhow!("{e:?}"))?;
        draw_limits(&mut chart, &p.limits, x0, x1)?;
        for s in &p.series {
            let c = s.color;
            let anno = chart
                .draw_series(
                    s.points
                        .iter()
                        .filter(|q| q.0.is_finite() && q.1.is_finite())
                        .map(|&q| Circle::new(q, 2, c.mix(0.6).filled())),
                )
                .map_err(|e| anyhow!("{e:?}"))?;
            if !s.label.is_empty() {
                anno.label(s.label.clone())
                    .legend(move |(x, y)| Circle::new((x + 9, y), 4, c.filled()));
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(200, 200, 200))
            .label_font(("sans-serif", 13))
            .position(SeriesLabelPosition::LowerRight)
            .draw()
            .map_err(|e| anyhow!("{e:?}"))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `panels` drawn on a w × h bitmap (RGB bytes).
    fn rendered(w: u32, h: u32, panels: &[Panel]) -> Vec<u8> {
        init_font();
        let mut buf = vec![255u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            draw(&root, "t", "x", panels).unwrap();
            root.present().unwrap();
        }
        buf
    }

    /// A pixel within `tol` of colour `c` in every channel.
    fn is_colour(px: &[u8], c: RGBColor, tol: i32) -> bool {
        (px[0] as i32 - c.0 as i32).abs() < tol
            && (px[1] as i32 - c.1 as i32).abs() < tol
            && (px[2] as i32 - c.2 as i32).abs() < tol
    }

    #[test]
    fn decimation_keeps_the_envelope() {
        let pts: Vec<(f64, f64)> = (0..100_000)
            .map(|k| (k as f64, if k == 77_777 { 9.0 } else { (k as f64).sin() }))
            .collect();
        let d = decimate(&pts, 4000);
        assert!(d.len() <= 4001);
        assert!(d.iter().any(|p| p.1 == 9.0), "the spike survives");
        assert_eq!(d.last(), pts.last());
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0), "in order");
    }

    /// Tick labels: round-off at zero is "0", whole numbers have no ".0", and a tiny axis
    /// keeps its digits (a fixed resolution labelled every tick of 0–2.8e-7 "0").
    #[test]
    fn tick_labels_name_their_value() {
        assert_eq!(tick(-1e-17, 0.9), "0");
        assert_eq!(tick(0.30000000000000004, 0.9), "0.3");
        assert_eq!(tick(16.0, 40.0), "16");
        assert_eq!(tick(-0.25, 0.9), "-0.25");
        assert_eq!(tick(2.8e-7, 3e-7), "0.00000028");
        assert_ne!(tick(1e-7, 3e-7), tick(2e-7, 3e-7));
        assert_eq!(tick(1000.0, 3000.0), "1000");
    }

    /// A series of one point is drawn (a dot), where segments alone draw nothing.
    #[test]
    fn a_one_point_series_is_drawn() {
        let panels = [Panel {
            y_label: "y".into(),
            series: vec![
                Series {
                    label: String::new(),
                    points: vec![(0.0, 0.0), (10.0, 0.0)],
                    color: COLORS[0],
                    dashed: false,
                },
                Series {
                    label: String::new(),
                    points: vec![(5.0, 1.0)],
                    color: COLORS[1],
                    dashed: false,
                },
            ],
            limits: vec![],
        }];
        let buf = rendered(300, 200, &panels);
        let drawn = buf.chunks(3).any(|px| is_colour(px, COLORS[1], 30));
        assert!(drawn, "the one-point series is on the figure");
    }

    /// A trace that jumps between its panel's extremes every pixel stays inside its panel:
    /// nothing of its colour appears in the (empty) panel above it.
    #[test]
    fn a_chattering_series_stays_in_its_panel() {
        let (w, h) = (400u32, 400u32);
        let zigzag: Vec<(f64, f64)> = (0..300)
            .map(|k| (k as f64, if k % 2 == 0 { 0.0 } else { 15.0 }))
            .collect();
        let panels = [
            Panel::new("empty"),
            Panel {
                y_label: "current [A]".into(),
                series: vec![Series {
                    label: String::new(),
                    points: zigzag,
                    color: COLORS[1],
                    dashed: false,
                }],
                limits: vec![],
            },
        ];
        let buf = rendered(w, h, &panels);
        let is_series = |px: &[u8]| is_colour(px, COLORS[1], 40);
        let upper_half = &buf[..(w * h / 2 * 3) as usize];
        let stray = upper_half.chunks(3).filter(|px| is_series(px)).count();
        let lower_half = &buf[(w * h / 2 * 3) as usize..];
        let drawn = lower_half.chunks(3).filter(|px| is_series(px)).count();
        assert!(drawn > 1000, "the series is drawn ({drawn} pixels)");
        assert_eq!(stray, 0, "pixels of the series above its panel");
    }
}
