//! PNG plots (DESIGN §5.5), drawn with `plotters` into an RGB buffer and encoded by its bitmap
//! encoder, with the DejaVu Sans font embedded (assets/fonts, Bitstream Vera licence) so that no
//! system font is needed.
//!
//! * [`open_water`]: K_T, 10K_Q and η against J, computed (lines and dots) and measured (circles).

use std::path::Path;
use std::sync::Once;

use plotters::chart::SeriesLabelPosition;
use plotters::prelude::{
    BLACK, BLUE, BitMapBackend, ChartBuilder, Circle, EmptyElement, IntoDrawingArea, LineSeries, PathElement, RED,
    RGBColor, WHITE,
};
use plotters::style::{Color, FontStyle, register_font};

static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

const GREEN: RGBColor = RGBColor(0, 140, 60);

fn register() {
    REGISTER.call_once(|| {
        // The embedded font is a valid TrueType file; a failure would only lose the labels.
        let _ = register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One coordinate of a point (K_T, 10K_Q or η).
type Coordinate = fn(&OpenWaterPoint) -> f64;

/// One open-water point: J, K_T, 10K_Q, η (NaN where η is undefined: the point is not drawn).
pub type OpenWaterPoint = (f64, f64, f64, f64);

/// Draws the computed open-water curve `computed` and the measured points `measured` into the
/// PNG `path`, titled `title`. Atomic: drawn into `<path>.tmp.png` in the same folder, then renamed.
///
/// # Errors
/// The drawing or the file's message.
pub fn open_water(
    path: &Path,
    title: &str,
    computed: &[OpenWaterPoint],
    measured: &[OpenWaterPoint],
) -> Result<(), String> {
    register();
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp.png");
    let tmp = std::path::PathBuf::from(tmp);
    {
        let root = BitMapBackend::new(&tmp, (900, 640)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let all = computed.iter().chain(measured);
        let (j_lo, j_hi) = all
            .clone()
            .fold((f64::MAX, f64::MIN), |(lo, hi), p| (lo.min(p.0), hi.max(p.0)));
        let y_hi = all
            .flat_map(|p| [p.1, p.2, p.3])
            .filter(|v| v.is_finite())
            .fold(0.0f64, f64::max);
        let pad = 0.05 * (j_hi - j_lo).max(0.1);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 24))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .build_cartesian_2d((j_lo - pad)..(j_hi + pad), 0.0..(1.1 * y_hi).max(0.1))
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("J")
            .y_desc("KT, 10 KQ, eta")
            .label_style(("sans-serif", 16))
            .draw()
            .map_err(|e| e.to_string())?;
        let series: [(&str, RGBColor, Coordinate); 3] =
            [("KT", BLUE, |p| p.1), ("10 KQ", RED, |p| p.2), ("eta", GREEN, |p| p.3)];
        for (name, color, value) in series {
            // An undefined value (η where K_T or K_Q ≤ 0 is NaN) leaves its point out.
            let line: Vec<(f64, f64)> = computed
                .iter()
                .filter(|p| value(p).is_finite())
                .map(|p| (p.0, value(p)))
                .collect();
            chart
                .draw_series(LineSeries::new(line.clone(), color.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(format!("{name} computed"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            chart
                .draw_series(line.iter().map(|&(x, y)| Circle::new((x, y), 3, color.filled())))
                .map_err(|e| e.to_string())?;
            if !measured.is_empty() {
                chart
                    .draw_series(
                        measured
                            .iter()
                            .filter(|p| value(p).is_finite())
                            .map(|p| EmptyElement::at((p.0, value(p))) + Circle::new((0, 0), 6, color.stroke_width(2))),
                    )
                    .map_err(|e| e.to_string())?
                    .label(format!("{name} measured"))
                    .legend(move |(x, y)| Circle::new((x + 10, y), 6, color.stroke_width(2)));
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
}
