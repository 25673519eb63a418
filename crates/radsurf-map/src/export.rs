//! Snapshot export: the map's layers as PNG images with a colour scale and legend, and as a
//! JSON grid with the found sources. Everything here returns bytes; writing files is the
//! caller's business.

use crate::font::{draw_text, text_width};
use crate::locate::FoundSource;
use crate::map::{Map, MapStats};
use radsurf_math::Point;
use serde::Serialize;

/// A layer of the snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layer {
    /// Posterior mean activity.
    Mean,
    /// Posterior standard deviation.
    Std,
    /// Entropy, bits.
    Entropy,
    /// Mutual information with the prior, bits.
    Information,
    /// Exposure.
    Exposure,
}

impl Layer {
    /// Every layer.
    pub const ALL: [Layer; 5] = [
        Layer::Mean,
        Layer::Std,
        Layer::Entropy,
        Layer::Information,
        Layer::Exposure,
    ];

    /// File stem.
    pub fn name(self) -> &'static str {
        match self {
            Layer::Mean => "mean",
            Layer::Std => "std",
            Layer::Entropy => "entropy",
            Layer::Information => "information",
            Layer::Exposure => "exposure",
        }
    }

    fn title(self) -> &'static str {
        match self {
            Layer::Mean => "POSTERIOR MEAN ACTIVITY (CPS AT 1 M)",
            Layer::Std => "POSTERIOR STD (CPS AT 1 M)",
            Layer::Entropy => "ENTROPY (BITS)",
            Layer::Information => "INFORMATION GAINED (BITS)",
            Layer::Exposure => "EXPOSURE (S/M2) AND TRACKS",
        }
    }

    fn log_scale(self) -> bool {
        matches!(self, Layer::Mean | Layer::Std | Layer::Exposure)
    }
}

/// What to draw over the layers.
#[derive(Debug, Clone, Default)]
pub struct Overlay {
    /// Polylines of the robots' tracks.
    pub tracks: Vec<Vec<Point>>,
    /// Polygons (Voronoi cells) to outline.
    pub cells: Vec<Vec<Point>>,
    /// Robots' current positions.
    pub robots: Vec<Point>,
    /// Ground-truth sources, when known.
    pub true_sources: Vec<Point>,
}

/// The map's layers evaluated on its whole grid.
#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    /// Scenario or swarm name.
    pub name: String,
    /// Lower-left corner of cell (0, 0).
    pub origin: [f64; 2],
    /// Cell side, metres.
    pub cell_size_m: f64,
    /// Columns.
    pub nx: usize,
    /// Rows (row 0 is the southernmost).
    pub ny: usize,
    /// Target entropy, bits.
    pub target_bits: f64,
    /// Prior bounds.
    pub prior: [f64; 2],
    /// Region statistics.
    pub stats: StatsJson,
    /// Map digest (hex).
    pub digest: String,
    /// Row-major layers, `None` outside the region.
    pub layers: Layers,
    /// Sources found.
    pub sources: Vec<FoundSource>,
}

/// [`MapStats`] for JSON.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct StatsJson {
    /// Cells in the region.
    pub region_cells: u64,
    /// Cells at target.
    pub at_target: u64,
    /// Fraction at target.
    pub fraction_at_target: f64,
    /// Mean entropy, bits.
    pub mean_entropy_bits: f64,
    /// Records held.
    pub records: usize,
}

impl From<MapStats> for StatsJson {
    fn from(s: MapStats) -> Self {
        Self {
            region_cells: s.region_cells,
            at_target: s.at_target,
            fraction_at_target: s.fraction_at_target,
            mean_entropy_bits: s.mean_entropy_bits,
            records: s.records,
        }
    }
}

/// The layers, row-major from the south-west cell.
#[derive(Debug, Clone, Serialize)]
pub struct Layers {
    /// Posterior mean.
    pub mean: Vec<Option<f64>>,
    /// Posterior standard deviation.
    pub std: Vec<Option<f64>>,
    /// Entropy, bits.
    pub entropy_bits: Vec<Option<f64>>,
    /// Mutual information, bits.
    pub mutual_information_bits: Vec<Option<f64>>,
    /// Exposure.
    pub exposure: Vec<Option<f64>>,
}

impl Snapshot {
    /// Evaluates every layer of `map` (refreshing it first).
    pub fn new(name: &str, map: &mut Map, sources: Vec<FoundSource>) -> Self {
        let stats = map.stats();
        let g = *map.grid();
        let prior = map.config().prior;
        let hmax = prior.max_entropy_bits();
        let n = g.len();
        let mut layers = Layers {
            mean: Vec::with_capacity(n),
            std: Vec::with_capacity(n),
            entropy_bits: Vec::with_capacity(n),
            mutual_information_bits: Vec::with_capacity(n),
            exposure: Vec::with_capacity(n),
        };
        // Untouched cells all share the prior's layers.
        let (prior_mean, prior_std) = prior.mean_std_unchecked(0.0, 0.0);
        for j in 0..g.ny() {
            for i in 0..g.nx() {
                match map.cell(i, j) {
                    Some(c) => {
                        let (m, s) = if c.exposure == 0.0 && c.counts == 0.0 {
                            (prior_mean, prior_std)
                        } else {
                            prior.mean_std_unchecked(c.counts.max(0.0), c.exposure.max(0.0))
                        };
                        layers.mean.push(Some(m));
                        layers.std.push(Some(s));
                        layers.entropy_bits.push(Some(c.entropy_bits));
                        layers
                            .mutual_information_bits
                            .push(Some(hmax - c.entropy_bits));
                        layers.exposure.push(Some(c.exposure));
                    }
                    None => {
                        layers.mean.push(None);
                        layers.std.push(None);
                        layers.entropy_bits.push(None);
                        layers.mutual_information_bits.push(None);
                        layers.exposure.push(None);
                    }
                }
            }
        }
        Self {
            name: name.to_string(),
            origin: [g.origin().x, g.origin().y],
            cell_size_m: g.cell(),
            nx: g.nx(),
            ny: g.ny(),
            target_bits: map.config().target_bits,
            prior: [prior.alpha_min(), prior.alpha_max()],
            stats: stats.into(),
            digest: map.digest().iter().map(|b| format!("{b:02x}")).collect(),
            layers,
            sources,
        }
    }

    /// The snapshot as JSON text.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("snapshot serialises")
    }

    fn values(&self, layer: Layer) -> &[Option<f64>] {
        match layer {
            Layer::Mean => &self.layers.mean,
            Layer::Std => &self.layers.std,
            Layer::Entropy => &self.layers.entropy_bits,
            Layer::Information => &self.layers.mutual_information_bits,
            Layer::Exposure => &self.layers.exposure,
        }
    }

    /// A PNG image of `layer` with its colour scale, legend and `overlay`.
    pub fn png(&self, layer: Layer, overlay: &Overlay) -> Vec<u8> {
        let vals = self.values(layer);
        // Colour range.
        let (lo, hi) = match layer {
            Layer::Mean | Layer::Std => (self.prior[0].max(1e-12), self.prior[1]),
            Layer::Entropy | Layer::Information => {
                let (mut a, mut b) = (f64::INFINITY, f64::NEG_INFINITY);
                for v in vals.iter().flatten() {
                    a = a.min(*v);
                    b = b.max(*v);
                }
                if !a.is_finite() || b - a < 1e-9 {
                    (a.min(0.0), a.max(0.0) + 1.0)
                } else {
                    (a, b)
                }
            }
            Layer::Exposure => {
                let hi = vals.iter().flatten().copied().fold(0.0, f64::max).max(1e-6);
                (hi * 1e-4, hi)
            }
        };
        let scale = if layer.log_scale() {
            Scale::Log(lo, hi)
        } else {
            Scale::Linear(lo, hi)
        };
        let frame = Frame {
            origin: self.origin,
            cell_size_m: self.cell_size_m,
            nx: self.nx,
            ny: self.ny,
        };
        let tracks = layer == Layer::Exposure || layer == Layer::Entropy;
        render(
            &frame,
            vals,
            scale,
            layer.title(),
            tracks,
            overlay,
            &self.sources,
        )
    }
}

/// How values map to colours.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scale {
    /// Linear from the first to the second value.
    Linear(f64, f64),
    /// Logarithmic from the first to the second value (both > 0).
    Log(f64, f64),
}

/// Where a grid of values sits in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Lower-left corner of cell (0, 0).
    pub origin: [f64; 2],
    /// Cell side, metres.
    pub cell_size_m: f64,
    /// Columns.
    pub nx: usize,
    /// Rows (row 0 is the southernmost).
    pub ny: usize,
}

/// A PNG image of row-major `vals` (`None`: outside the region) on `frame`, coloured by
/// `scale` with its legend, titled `title`, with `overlay` (tracks only if `tracks`) and the
/// found `sources`.
pub fn render(
    frame: &Frame,
    vals: &[Option<f64>],
    scale: Scale,
    title: &str,
    tracks: bool,
    overlay: &Overlay,
    sources: &[FoundSource],
) -> Vec<u8> {
    let (lo, hi, log) = match scale {
        Scale::Linear(a, b) => (a, b, false),
        Scale::Log(a, b) => (a.max(1e-300), b.max(a.max(1e-300) * (1.0 + 1e-9)), true),
    };
    let hi = if hi > lo { hi } else { lo + 1.0 };
    let norm = |v: f64| -> f64 {
        if log {
            let (a, b) = (lo.log10(), hi.log10());
            ((v.max(lo).log10() - a) / (b - a)).clamp(0.0, 1.0)
        } else {
            ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
        }
    };
    let (nx, ny, origin, cell) = (frame.nx, frame.ny, frame.origin, frame.cell_size_m);
    let s = (720 / nx.max(ny)).clamp(1, 12);
    let (mw, mh) = (nx * s, ny * s);
    let (left, top, legend) = (12usize, 34usize, 150usize);
    let (w, h) = (left + mw + legend, top + mh + 16);
    let mut img = Canvas::new(w, h, [255, 255, 255]);
    for j in 0..ny {
        for i in 0..nx {
            let colour = match vals[j * nx + i] {
                Some(v) => viridis(norm(v)),
                None => [225, 225, 225],
            };
            let (px, py) = (left + i * s, top + (ny - 1 - j) * s);
            img.fill(px, py, s, s, colour);
        }
    }
    // Overlays, in world coordinates.
    let to_px = |p: Point| -> (f64, f64) {
        let x = left as f64 + (p.x - origin[0]) / cell * s as f64;
        let y = top as f64 + mh as f64 - (p.y - origin[1]) / cell * s as f64;
        (x, y)
    };
    for poly in &overlay.cells {
        for k in 0..poly.len() {
            img.line(
                to_px(poly[k]),
                to_px(poly[(k + 1) % poly.len()]),
                [40, 40, 40],
            );
        }
    }
    let track_colour = [255, 255, 255];
    if tracks {
        for t in &overlay.tracks {
            for k in 1..t.len() {
                img.line(to_px(t[k - 1]), to_px(t[k]), track_colour);
            }
        }
    }
    for &p in &overlay.true_sources {
        let (x, y) = to_px(p);
        img.line((x - 5.0, y - 5.0), (x + 5.0, y + 5.0), [0, 0, 0]);
        img.line((x - 5.0, y + 5.0), (x + 5.0, y - 5.0), [0, 0, 0]);
    }
    for f in sources {
        let (x, y) = to_px(Point::new(f.position[0], f.position[1]));
        img.circle(x, y, 6.0, [255, 40, 40]);
    }
    for &p in &overlay.robots {
        let (x, y) = to_px(p);
        img.fill(
            (x - 2.0).max(0.0) as usize,
            (y - 2.0).max(0.0) as usize,
            5,
            5,
            [255, 0, 255],
        );
    }
    // Title and legend.
    img.text(title, left, 10, 2, [0, 0, 0]);
    let (bx, by, bw, bh) = (left + mw + 14, top, 22usize, mh.max(120));
    for y in 0..bh.min(h - by) {
        let t = 1.0 - y as f64 / (bh - 1).max(1) as f64;
        img.fill(bx, by + y, bw, 1, viridis(t));
    }
    for k in 0..=4 {
        let t = f64::from(k) / 4.0;
        let v = if log {
            10f64.powf(lo.log10() + t * (hi.log10() - lo.log10()))
        } else {
            lo + t * (hi - lo)
        };
        let y = by + ((1.0 - t) * (bh - 1) as f64) as usize;
        img.fill(bx + bw, y, 4, 1, [0, 0, 0]);
        img.text(
            &label(v),
            bx + bw + 9,
            y.saturating_sub(3).min(h - 8),
            1,
            [0, 0, 0],
        );
    }
    if !sources.is_empty() {
        img.text("O FOUND", bx, (by + bh + 2).min(h - 8), 1, [200, 30, 30]);
    }
    if !overlay.true_sources.is_empty() {
        img.text("X TRUE", bx + 54, (by + bh + 2).min(h - 8), 1, [0, 0, 0]);
    }
    img.encode()
}

/// A line plot of named series of `(x, y)` with `y` in `[0, 1]` (fractions), as PNG: axes
/// with ticks, one colour per series and a legend.
pub fn plot_fractions(title: &str, x_label: &str, series: &[(String, Vec<(f64, f64)>)]) -> Vec<u8> {
    const COLOURS: [[u8; 3]; 6] = [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
    ];
    let (w, h) = (820usize, 520usize);
    let (left, right, top, bottom) = (60usize, 170usize, 40usize, 50usize);
    let (pw, ph) = (w - left - right, h - top - bottom);
    let xmax = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.0))
        .fold(1.0, f64::max);
    let mut img = Canvas::new(w, h, [255, 255, 255]);
    img.text(title, left, 12, 2, [0, 0, 0]);
    let to_px = |x: f64, y: f64| {
        (
            left as f64 + x / xmax * pw as f64,
            top as f64 + (1.0 - y.clamp(0.0, 1.0)) * ph as f64,
        )
    };
    for k in 0..=5 {
        let y = f64::from(k) / 5.0;
        let (_, py) = to_px(0.0, y);
        img.line((left as f64, py), ((left + pw) as f64, py), [225, 225, 225]);
        img.text(
            &format!("{:.1}", y),
            20,
            (py as usize).saturating_sub(3),
            1,
            [0, 0, 0],
        );
        let x = xmax * f64::from(k) / 5.0;
        let (px, _) = to_px(x, 0.0);
        img.line((px, top as f64), (px, (top + ph) as f64), [225, 225, 225]);
        img.text(
            &label(x),
            (px as usize).saturating_sub(10),
            top + ph + 8,
            1,
            [0, 0, 0],
        );
    }
    img.line(
        (left as f64, top as f64),
        (left as f64, (top + ph) as f64),
        [0, 0, 0],
    );
    img.line(
        (left as f64, (top + ph) as f64),
        ((left + pw) as f64, (top + ph) as f64),
        [0, 0, 0],
    );
    img.text(
        x_label,
        left + pw / 2 - text_width(x_label, 1) / 2,
        top + ph + 26,
        1,
        [0, 0, 0],
    );
    for (k, (name, pts)) in series.iter().enumerate() {
        let c = COLOURS[k % COLOURS.len()];
        for win in pts.windows(2) {
            let (a, b) = (to_px(win[0].0, win[0].1), to_px(win[1].0, win[1].1));
            img.line(a, b, c);
            img.line((a.0, a.1 + 1.0), (b.0, b.1 + 1.0), c);
        }
        let ly = top + 10 + 16 * k;
        img.fill(left + pw + 15, ly, 20, 3, c);
        img.text(name, left + pw + 40, ly.saturating_sub(2), 1, [0, 0, 0]);
    }
    img.encode()
}

fn label(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(0.01..10_000.0).contains(&a) {
        format!("{v:.1e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// The viridis colour map through nine of its control points.
fn viridis(t: f64) -> [u8; 3] {
    const C: [[f64; 3]; 9] = [
        [68.0, 1.0, 84.0],
        [71.0, 44.0, 122.0],
        [59.0, 81.0, 139.0],
        [44.0, 113.0, 142.0],
        [33.0, 144.0, 141.0],
        [39.0, 173.0, 129.0],
        [92.0, 200.0, 99.0],
        [170.0, 220.0, 50.0],
        [253.0, 231.0, 37.0],
    ];
    let x = t.clamp(0.0, 1.0) * 8.0;
    let k = (x.floor() as usize).min(7);
    let f = x - k as f64;
    let mut out = [0u8; 3];
    for c in 0..3 {
        out[c] = (C[k][c] + f * (C[k + 1][c] - C[k][c])).round() as u8;
    }
    out
}

/// An RGB raster.
struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    fn new(w: usize, h: usize, bg: [u8; 3]) -> Self {
        let mut px = Vec::with_capacity(w * h * 3);
        for _ in 0..w * h {
            px.extend_from_slice(&bg);
        }
        Self { w, h, px }
    }
    fn set(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < self.w && y < self.h {
            let k = 3 * (y * self.w + x);
            self.px[k..k + 3].copy_from_slice(&c);
        }
    }
    fn fill(&mut self, x: usize, y: usize, w: usize, h: usize, c: [u8; 3]) {
        for yy in y..(y + h).min(self.h) {
            for xx in x..(x + w).min(self.w) {
                self.set(xx, yy, c);
            }
        }
    }
    fn line(&mut self, a: (f64, f64), b: (f64, f64), c: [u8; 3]) {
        let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).clamp(1, 100_000);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
            if x >= 0.0 && y >= 0.0 {
                self.set(x as usize, y as usize, c);
            }
        }
    }
    fn circle(&mut self, x: f64, y: f64, r: f64, c: [u8; 3]) {
        let n = 48;
        for k in 0..n {
            let (t0, t1) = (
                std::f64::consts::TAU * k as f64 / n as f64,
                std::f64::consts::TAU * (k + 1) as f64 / n as f64,
            );
            self.line(
                (x + r * t0.cos(), y + r * t0.sin()),
                (x + r * t1.cos(), y + r * t1.sin()),
                c,
            );
        }
    }
    fn text(&mut self, s: &str, x: usize, y: usize, scale: usize, c: [u8; 3]) {
        let _ = text_width(s, scale);
        let mut lit = Vec::new();
        draw_text(s, x, y, scale, |px, py| lit.push((px, py)));
        for (px, py) in lit {
            self.set(px, py, c);
        }
    }
    fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.w as u32, self.h as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut wr = enc.write_header().expect("PNG header to memory");
            wr.write_image_data(&self.px).expect("PNG data to memory");
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map_tests::{config, track};

    #[test]
    fn snapshot_has_every_layer_and_valid_images() {
        let mut m = Map::new(config(40.0)).unwrap();
        m.merge_all(&track(1, 20, (5.0, 20.0), |s| 5 + s % 3));
        let snap = Snapshot::new("test", &mut m, Vec::new());
        assert_eq!(snap.layers.mean.len(), 40 * 40);
        let v: serde_json::Value = serde_json::from_str(&snap.to_json()).unwrap();
        assert_eq!(v["nx"], 40);
        assert!(v["layers"]["entropy_bits"][0].is_number());
        assert_eq!(v["digest"].as_str().unwrap().len(), 64);
        let overlay = Overlay {
            tracks: vec![vec![Point::new(5.0, 20.0), Point::new(19.0, 22.0)]],
            robots: vec![Point::new(19.0, 22.0)],
            ..Overlay::default()
        };
        for layer in Layer::ALL {
            let png = snap.png(layer, &overlay);
            assert_eq!(&png[1..4], b"PNG");
            let dec = png::Decoder::new(std::io::Cursor::new(png));
            let reader = dec.read_info().unwrap();
            assert!(reader.info().width > 400);
        }
    }
}
