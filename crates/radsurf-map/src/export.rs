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

    /// What the colour scale is and, where it helps, what the values mean.
    fn note(self) -> &'static str {
        match self {
            Layer::Mean | Layer::Std => {
                "LOG SCALE FITTED TO THE VALUES (AT MOST 4 DECADES BELOW THE LARGEST)"
            }
            Layer::Entropy => {
                "LINEAR SCALE FITTED TO THE VALUES. ENTROPY OF A CONTINUOUS QUANTITY: BELOW 0 WHERE ITS SPREAD (SD) IS UNDER ABOUT 0.25 CPS"
            }
            Layer::Information => "LINEAR SCALE FITTED TO THE VALUES: BITS LEARNT SINCE THE PRIOR",
            Layer::Exposure => "LOG SCALE, 4 DECADES BELOW THE LARGEST, ONE COLOUR PER ROBOT",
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
    /// Robots' current positions (robot `k` here is robot `k` of `tracks`).
    pub robots: Vec<Point>,
    /// The robots' ids in the same order, for the key (empty: numbered from 1).
    pub ids: Vec<u32>,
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

    /// The values of `layer`, row-major from the south-west cell, `None` outside the region.
    pub fn values(&self, layer: Layer) -> &[Option<f64>] {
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
        // Colour range, fitted to the values: the smallest and largest (log layers: at most
        // four decades below the largest).
        let (mut a, mut b) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in vals.iter().flatten() {
            if !layer.log_scale() || *v > 0.0 {
                a = a.min(*v);
                b = b.max(*v);
            }
        }
        let (lo, hi) = if !a.is_finite() {
            (0.0, 1.0)
        } else if layer.log_scale() {
            (a.max(b * 1e-4), b)
        } else if b - a < 1e-9 {
            (a - 0.5, a + 0.5)
        } else {
            (a, b)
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
            layer.note(),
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

/// Colours of the robots' tracks and markers, by their place in the overlay (the key names
/// them): bright or dark enough to stand out on every colour of the viridis map.
pub const ROBOT_COLOURS: [[u8; 3]; 8] = [
    [255, 255, 255],
    [255, 140, 0],
    [255, 0, 255],
    [0, 230, 255],
    [0, 0, 0],
    [255, 60, 60],
    [160, 160, 160],
    [255, 190, 220],
];

/// The colour of the robot at place `k` of an overlay.
pub fn robot_colour(k: usize) -> [u8; 3] {
    ROBOT_COLOURS[k % ROBOT_COLOURS.len()]
}

/// A tick step for `span` metres: 1, 2 or 5 times a power of ten, giving 3 to 8 ticks.
fn tick_step(span: f64) -> f64 {
    let raw = (span / 5.0).max(1e-9);
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|&st| st >= raw)
        .unwrap_or(10.0 * p)
}

/// An axis label: whole metres when the step is, else as many decimals as the step has.
fn tick_label(t: f64, step: f64) -> String {
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    format!("{t:.decimals$}")
}

/// A PNG image of row-major `vals` (`None`: outside the region) on `frame`, coloured by
/// `scale` with its legend, titled `title` with `note` under it (what the scale is fitted to,
/// what the values mean), with axes in metres, `overlay` (tracks only if `tracks`, one colour
/// per robot, named in the key) and the found `sources`.
#[allow(clippy::too_many_arguments)]
pub fn render(
    frame: &Frame,
    vals: &[Option<f64>],
    scale: Scale,
    title: &str,
    note: &str,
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
    // Margins: the title and its note above, the y axis's labels on the left, the x axis's
    // below, the colour bar and the key on the right.
    let (left, top, bottom) = (48usize, 44usize, 34usize);
    // The key: found and true sources, then one line per robot.
    let mut key: Vec<(String, [u8; 3], char)> = Vec::new();
    if !sources.is_empty() {
        key.push(("FOUND SOURCE".into(), [230, 30, 30], 'o'));
    }
    if !overlay.true_sources.is_empty() {
        key.push(("TRUE SOURCE".into(), [0, 0, 0], 'x'));
    }
    let robots = overlay.robots.len().max(overlay.tracks.len());
    for k in 0..robots {
        let id = overlay.ids.get(k).map_or(k as u32 + 1, |&id| id);
        let what = if tracks && k < overlay.tracks.len() {
            "TRACK, LAST POSITION"
        } else {
            "POSITION"
        };
        key.push((format!("ROBOT {id}: {what}"), robot_colour(k), 's'));
    }
    // Wide enough for the colour bar's labels and the longest line of the key.
    let widest = key
        .iter()
        .map(|k| crate::font::text_width(&k.0, 1))
        .max()
        .unwrap_or(0);
    let legend = (14 + 14 + widest + 8).max(150);
    let bh = mh.max(120);
    let key_top = top + bh + 16;
    let key_end = key_top + 12 * key.len();
    let (w, h) = (left + mw + legend, (top + mh + bottom).max(key_end + 6));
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
    // Axes in metres: ticks and labels along the bottom and the left of the map.
    let (wx, wy) = (nx as f64 * cell, ny as f64 * cell);
    let step = tick_step(wx.max(wy));
    let mut t = (origin[0] / step).ceil() * step;
    while t <= origin[0] + wx + 1e-9 {
        let x = left + ((t - origin[0]) / cell * s as f64).round() as usize;
        img.fill(x.min(left + mw - 1), top + mh, 1, 5, [0, 0, 0]);
        let l = tick_label(t, step);
        let lw = crate::font::text_width(&l, 1);
        img.text(&l, x.saturating_sub(lw / 2), top + mh + 8, 1, [0, 0, 0]);
        t += step;
    }
    let mut t = (origin[1] / step).ceil() * step;
    while t <= origin[1] + wy + 1e-9 {
        let y = top + mh - ((t - origin[1]) / cell * s as f64).round() as usize;
        let y = y.min(top + mh - 1);
        img.fill(left - 5, y, 5, 1, [0, 0, 0]);
        let l = tick_label(t, step);
        let lw = crate::font::text_width(&l, 1);
        img.text(
            &l,
            (left - 8).saturating_sub(lw),
            y.saturating_sub(3),
            1,
            [0, 0, 0],
        );
        t += step;
    }
    let axis = "EAST (M)";
    img.text(
        axis,
        left + mw / 2 - crate::font::text_width(axis, 1).min(mw) / 2,
        top + mh + 20,
        1,
        [0, 0, 0],
    );
    img.text("NORTH (M)", 2, top - 10, 1, [0, 0, 0]);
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
    if tracks {
        for (k, t) in overlay.tracks.iter().enumerate() {
            for q in 1..t.len() {
                img.line(to_px(t[q - 1]), to_px(t[q]), robot_colour(k));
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
        img.circle(x, y, 6.0, [230, 30, 30]);
    }
    // Robots: a square of the robot's colour with a dark border, kept inside the map.
    let clamp = |v: f64, lo: usize, hi: usize| (v.round().max(lo as f64) as usize).min(hi);
    for (k, &p) in overlay.robots.iter().enumerate() {
        let (x, y) = to_px(p);
        let (x, y) = (
            clamp(x, left + 3, left + mw - 4),
            clamp(y, top + 3, top + mh - 4),
        );
        img.fill(x - 3, y - 3, 7, 7, [30, 30, 30]);
        img.fill(x - 2, y - 2, 5, 5, robot_colour(k));
    }
    // Title, note, colour bar with its labels, and the key below them.
    img.text(title, left, 8, 2, [0, 0, 0]);
    img.text(note, left, 25, 1, [60, 60, 60]);
    let (bx, by, bw) = (left + mw + 14, top, 22usize);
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
    for (n, (text, colour, mark)) in key.iter().enumerate() {
        let (x, y) = (bx, key_top + 12 * n);
        let (cx, cy) = (x as f64 + 4.0, y as f64 + 3.0);
        match mark {
            'o' => img.circle(cx, cy, 4.0, *colour),
            'x' => {
                img.line((cx - 3.0, cy - 3.0), (cx + 3.0, cy + 3.0), *colour);
                img.line((cx - 3.0, cy + 3.0), (cx + 3.0, cy - 3.0), *colour);
            }
            _ => {
                img.fill(x, y, 9, 7, [30, 30, 30]);
                img.fill(x + 1, y + 1, 7, 5, *colour);
            }
        }
        img.text(text, x + 14, y, 1, [0, 0, 0]);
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

    fn decode(png: Vec<u8>) -> (usize, usize, Vec<[u8; 3]>) {
        let dec = png::Decoder::new(std::io::Cursor::new(png));
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        let px = buf[..info.buffer_size()]
            .chunks(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        (info.width as usize, info.height as usize, px)
    }

    #[test]
    fn images_colour_each_robot_keep_markers_inside_and_fit_the_scale_to_the_values() {
        let mut m = Map::new(config(40.0)).unwrap();
        m.merge_all(&track(1, 20, (5.0, 20.0), |s| 5 + s % 3));
        let snap = Snapshot::new("test", &mut m, Vec::new());
        // Two robots: one's last position at the region's very corner.
        let overlay = Overlay {
            tracks: vec![
                vec![Point::new(5.0, 20.0), Point::new(19.0, 22.0)],
                vec![Point::new(30.0, 5.0), Point::new(0.0, 0.0)],
            ],
            robots: vec![Point::new(19.0, 22.0), Point::new(0.0, 0.0)],
            ids: vec![3, 7],
            ..Overlay::default()
        };
        let (w, h, px) = decode(snap.png(Layer::Exposure, &overlay));
        let count = |c: [u8; 3]| px.iter().filter(|&&p| p == c).count();
        // Each robot's own colour: its track and a full 5 x 5 marker (the corner one too).
        for k in 0..2 {
            assert!(
                count(robot_colour(k)) >= 25 + 10,
                "robot {k}: {}",
                count(robot_colour(k))
            );
        }
        // The corner robot's marker is whole: its 5 x 5 core lies inside the image's map.
        let at = |x: usize, y: usize| px[y * w + x];
        let s = (720 / 40usize).clamp(1, 12);
        let (left, top) = (48, 44);
        let corner = (left + 3, top + 40 * s - 4);
        assert!(corner.0 < w && corner.1 < h);
        assert_eq!(at(corner.0, corner.1), robot_colour(1));
        // The std layer's scale is fitted to its values: the map shows several colours, not
        // one (it used to be coloured on the prior's range, 1-1000, far above its values).
        let (w, _, px) = decode(snap.png(Layer::Std, &overlay));
        let mut colours: Vec<[u8; 3]> = (top..top + 40 * s)
            .flat_map(|y| (left..left + 40 * s).map(move |x| (x, y)))
            .map(|(x, y)| px[y * w + x])
            .collect();
        colours.sort_unstable();
        colours.dedup();
        assert!(
            colours.len() > 10,
            "{} colours in the std map",
            colours.len()
        );
    }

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
