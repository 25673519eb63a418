//! Measurement records as ANSI N42.42-2011 XML (namespace `http://physics.nist.gov/N42/2011/N42`),
//! and back.
//!
//! Writing: the swarm is the document's one `RadInstrumentInformation` (the schema allows one a
//! document); each robot's detector is a `RadDetectorInformation` (`robot<id>`, gamma, a gross
//! counter). Each record is a `RadMeasurement` (`R<origin>-<seq>`) with its `StartDateTime`,
//! `RealTimeDuration`, its gross counts twice (a one-channel `Spectrum`, which every spectrum
//! reader takes, and `GrossCounts`, the standard's element for a counter), and the detector's
//! position at the middle of the record's segment as `RadInstrumentState` /
//! `RadDetectorState` `GeographicPoint`. A `radsurf:Record` element (a `RadMeasurementExtension`)
//! carries the record's exact local numbers, so that our own import gives back the very same
//! records (and map digest). The found sources go in `AnalysisResults` as `Nuclide`s with a
//! `SourcePosition`; their activity (cps at 1 m, not kBq) is in a `Remark`. No creation time is
//! written: the same records give the same bytes.
//!
//! Reading takes our files exactly, and files of other instruments from their standard
//! elements: start time, real time, counts (gross counts of a gamma detector, or the sum of a
//! spectrum's channels) and the geographic position, as a stationary record at that point with
//! the caller's calibration.

use crate::frame::{Frame, FrameError};
use radsurf_map::{FoundSource, Record};
use radsurf_math::civil::{format_utc, parse_datetime, parse_duration};
use radsurf_math::{Calibration, Point};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use thiserror::Error;

/// The N42-2011 namespace.
pub const N42_NS: &str = "http://physics.nist.gov/N42/2011/N42";
/// Our extension's namespace.
pub const RADSURF_NS: &str = "urn:radsurf:n42:1";
/// Origins given to the instruments of a foreign file, in the order their detectors appear.
pub const FOREIGN_ORIGIN_BASE: u32 = 1_000_000;

/// Why a file cannot be written or read; nothing is returned then.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum N42Error {
    /// Not well-formed XML.
    #[error("not XML: {0}")]
    Xml(String),
    /// An element is missing, repeated or has a value that cannot be used.
    #[error("line {line}: <{element}>: {reason}")]
    Element {
        /// 1-based line of the element.
        line: u32,
        /// Its name, with its id where it has one.
        element: String,
        /// What is wrong.
        reason: String,
    },
    /// A position does not convert.
    #[error(transparent)]
    Frame(#[from] FrameError),
}

/// What an export holds.
#[derive(Debug, Clone)]
pub struct Export<'a> {
    /// Scenario or swarm name.
    pub name: &'a str,
    /// Simulated time 0 as seconds since 1970-01-01T00:00:00Z.
    pub start_unix_s: i64,
    /// The records, in any order (written sorted by origin and sequence).
    pub records: &'a [Record],
    /// Found sources.
    pub sources: &'a [FoundSource],
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// `StartDateTime` of simulated time `t`: whole seconds, and microseconds when not zero.
fn datetime(start_unix_s: i64, t: f64) -> String {
    let whole = t.floor();
    let micros = ((t - whole) * 1e6).round() as u32;
    let (whole, micros) = if micros >= 1_000_000 {
        (whole + 1.0, 0)
    } else {
        (whole, micros)
    };
    format_utc(start_unix_s + whole as i64, micros)
}

fn point_xml(out: &mut String, indent: &str, lat: f64, lon: f64) {
    let _ = write!(
        out,
        "{indent}<GeographicPoint>\n{indent}\t<LatitudeValue>{lat:.9}</LatitudeValue>\n{indent}\t<LongitudeValue>{lon:.9}</LongitudeValue>\n{indent}</GeographicPoint>\n"
    );
}

/// The N42 document of `e` in `frame`.
pub fn export(frame: &Frame, e: &Export) -> Result<String, N42Error> {
    let mut records = e.records.to_vec();
    records.sort_by_key(|r| (r.origin, r.seq));
    let robots: Vec<u32> = records
        .iter()
        .map(|r| r.origin)
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    let mut x = String::new();
    x.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        x,
        "<RadInstrumentData xmlns=\"{N42_NS}\" xmlns:radsurf=\"{RADSURF_NS}\">"
    );
    x.push_str("\t<RadInstrumentDataCreatorName>radsurf</RadInstrumentDataCreatorName>\n");
    let list: Vec<String> = robots.iter().map(|r| r.to_string()).collect();
    let (lat0, lon0) = frame.origin();
    let _ = write!(
        x,
        "\t<RadInstrumentInformation id=\"swarm\">\n\t\t<Remark>{}: a swarm of {} robot(s) ({}); local frame {} with +x at bearing {} deg</Remark>\n\t\t<RadInstrumentManufacturerName>radsurf</RadInstrumentManufacturerName>\n\t\t<RadInstrumentModelName>radsurf swarm</RadInstrumentModelName>\n\t\t<RadInstrumentDescription>Mobile robots with gross-count gamma detectors, mapping by information surfing; origin {lat0}, {lon0}</RadInstrumentDescription>\n\t\t<RadInstrumentClassCode>Other</RadInstrumentClassCode>\n\t\t<RadInstrumentVersion>\n\t\t\t<RadInstrumentComponentName>Software</RadInstrumentComponentName>\n\t\t\t<RadInstrumentComponentVersion>radsurf {}</RadInstrumentComponentVersion>\n\t\t</RadInstrumentVersion>\n\t</RadInstrumentInformation>\n",
        esc(e.name),
        robots.len(),
        list.join(", "),
        esc(&frame.proj_string()),
        frame.bearing(),
        env!("CARGO_PKG_VERSION"),
    );
    for r in &robots {
        let _ = write!(
            x,
            "\t<RadDetectorInformation id=\"robot{r}\">\n\t\t<RadDetectorName>robot{r}</RadDetectorName>\n\t\t<RadDetectorCategoryCode>Gamma</RadDetectorCategoryCode>\n\t\t<RadDetectorKindCode>Other</RadDetectorKindCode>\n\t\t<RadDetectorDescription>robot {r}'s gross-count gamma detector</RadDetectorDescription>\n\t</RadDetectorInformation>\n"
        );
    }
    if robots.is_empty() {
        // The schema asks for at least one detector.
        x.push_str("\t<RadDetectorInformation id=\"none\">\n\t\t<RadDetectorCategoryCode>Gamma</RadDetectorCategoryCode>\n\t\t<RadDetectorKindCode>Other</RadDetectorKindCode>\n\t</RadDetectorInformation>\n");
    }
    x.push_str("\t<EnergyCalibration id=\"gross\">\n\t\t<Remark>One channel: gross counts over the detector's whole range.</Remark>\n\t\t<CoefficientValues>0 3000 0</CoefficientValues>\n\t</EnergyCalibration>\n");
    for r in &records {
        let mid = Point::new((r.p0[0] + r.p1[0]) / 2.0, (r.p0[1] + r.p1[1]) / 2.0);
        let (lat, lon) = frame.to_latlon(mid)?;
        let id = format!("R{}-{}", r.origin, r.seq);
        let dur = r.t1 - r.t0;
        let _ = write!(
            x,
            "\t<RadMeasurement id=\"{id}\">\n\t\t<MeasurementClassCode>Foreground</MeasurementClassCode>\n\t\t<StartDateTime>{}</StartDateTime>\n\t\t<RealTimeDuration>PT{dur}S</RealTimeDuration>\n\t\t<Spectrum id=\"{id}S\" radDetectorInformationReference=\"robot{o}\" energyCalibrationReference=\"gross\">\n\t\t\t<LiveTimeDuration>PT{dur}S</LiveTimeDuration>\n\t\t\t<ChannelData compressionCode=\"None\">{c}</ChannelData>\n\t\t</Spectrum>\n\t\t<GrossCounts id=\"{id}G\" radDetectorInformationReference=\"robot{o}\">\n\t\t\t<LiveTimeDuration>PT{dur}S</LiveTimeDuration>\n\t\t\t<CountData>{c}</CountData>\n\t\t</GrossCounts>\n\t\t<RadInstrumentState radInstrumentInformationReference=\"swarm\">\n\t\t\t<StateVector>\n",
            datetime(e.start_unix_s, r.t0),
            o = r.origin,
            c = r.counts,
        );
        point_xml(&mut x, "\t\t\t\t", lat, lon);
        let _ = write!(
            x,
            "\t\t\t</StateVector>\n\t\t</RadInstrumentState>\n\t\t<RadDetectorState radDetectorInformationReference=\"robot{o}\">\n\t\t\t<StateVector>\n",
            o = r.origin
        );
        point_xml(&mut x, "\t\t\t\t", lat, lon);
        let _ = write!(
            x,
            "\t\t\t</StateVector>\n\t\t</RadDetectorState>\n\t\t<radsurf:Record origin=\"{}\" seq=\"{}\" t0=\"{}\" t1=\"{}\" x0=\"{}\" y0=\"{}\" x1=\"{}\" y1=\"{}\" counts=\"{}\" chi=\"{}\" standoff_m=\"{}\" background_cps=\"{}\"/>\n\t</RadMeasurement>\n",
            r.origin, r.seq, r.t0, r.t1, r.p0[0], r.p0[1], r.p1[0], r.p1[1], r.counts, r.chi, r.standoff_m, r.background_cps
        );
    }
    if !e.sources.is_empty() {
        x.push_str("\t<AnalysisResults>\n\t\t<AnalysisAlgorithmName>radsurf point-source fit</AnalysisAlgorithmName>\n\t\t<AnalysisAlgorithmDescription>Joint Poisson maximum-likelihood fit of point sources to every record</AnalysisAlgorithmDescription>\n\t\t<NuclideAnalysisResults>\n");
        for (k, s) in e.sources.iter().enumerate() {
            let (lat, lon) = frame.to_latlon(Point::new(s.position[0], s.position[1]))?;
            let _ = write!(
                x,
                "\t\t\t<Nuclide id=\"source{}\">\n\t\t\t\t<Remark>activity {} cps at 1 m (sd {}); position ({}, {}) m local, sd ({}, {}) m</Remark>\n\t\t\t\t<NuclideIdentifiedIndicator>true</NuclideIdentifiedIndicator>\n\t\t\t\t<NuclideName>unidentified</NuclideName>\n\t\t\t\t<NuclideIDConfidenceDescription>localised point source</NuclideIDConfidenceDescription>\n\t\t\t\t<NuclideSourceGeometryCode>Point</NuclideSourceGeometryCode>\n\t\t\t\t<SourcePosition>\n",
                k + 1,
                s.activity,
                s.activity_sd,
                s.position[0],
                s.position[1],
                s.position_sd[0],
                s.position_sd[1]
            );
            point_xml(&mut x, "\t\t\t\t\t", lat, lon);
            x.push_str("\t\t\t\t</SourcePosition>\n\t\t\t</Nuclide>\n");
        }
        x.push_str("\t\t</NuclideAnalysisResults>\n\t</AnalysisResults>\n");
    }
    x.push_str("</RadInstrumentData>\n");
    Ok(x)
}

type Node<'a, 'i> = roxmltree::Node<'a, 'i>;

fn element_error(doc: &roxmltree::Document, n: Node, reason: impl Into<String>) -> N42Error {
    let name = n.tag_name().name();
    let element = match n.attribute("id") {
        Some(id) => format!("{name} id=\"{id}\""),
        None => name.to_string(),
    };
    N42Error::Element {
        line: doc.text_pos_at(n.range().start).row,
        element,
        reason: reason.into(),
    }
}

fn child<'a, 'i>(n: Node<'a, 'i>, name: &str) -> Option<Node<'a, 'i>> {
    n.children()
        .find(|c| c.is_element() && c.tag_name().name() == name)
}

fn text_of(doc: &roxmltree::Document, parent: Node, name: &str) -> Result<String, N42Error> {
    let c =
        child(parent, name).ok_or_else(|| element_error(doc, parent, format!("no <{name}>")))?;
    Ok(c.text().unwrap_or("").trim().to_string())
}

fn attr<T: std::str::FromStr>(
    doc: &roxmltree::Document,
    n: Node,
    name: &str,
) -> Result<T, N42Error> {
    let v = n
        .attribute(name)
        .ok_or_else(|| element_error(doc, n, format!("no attribute `{name}`")))?;
    v.parse()
        .map_err(|_| element_error(doc, n, format!("attribute `{name}` = `{v}` does not parse")))
}

/// Counts of a gross counter or spectrum: the sum of `ChannelData` (with N42's
/// `CountedZeroes`, where `0 n` stands for n empty channels) or `CountData`.
fn counts_of(
    doc: &roxmltree::Document,
    n: Node,
    text: &str,
    counted_zeroes: bool,
) -> Result<u64, N42Error> {
    let mut sum = 0.0f64;
    let mut skip = false;
    for tok in text.split_whitespace() {
        let v: f64 = tok
            .parse()
            .map_err(|_| element_error(doc, n, format!("`{tok}` is not a count")))?;
        if !(v.is_finite() && v >= 0.0) {
            return Err(element_error(doc, n, format!("`{tok}` is not a count")));
        }
        if skip {
            skip = false;
            continue;
        }
        if counted_zeroes && v == 0.0 {
            skip = true;
        }
        sum += v;
    }
    if sum.fract() != 0.0 || sum > u64::MAX as f64 {
        return Err(element_error(
            doc,
            n,
            format!("{sum} is not a whole number of counts"),
        ));
    }
    Ok(sum as u64)
}

/// The records of an N42-2011/2012 document. Measurements with a `radsurf:Record` are taken
/// exactly; others from their standard elements, with `cal` as their calibration, at their
/// `GeographicPoint` converted by `frame`, their origin numbered from
/// [`FOREIGN_ORIGIN_BASE`] by detector, and `start_unix_s` as simulated time 0. Every record
/// is checked as the map checks it; any error refuses the whole file.
pub fn import(
    text: &str,
    frame: &Frame,
    start_unix_s: i64,
    cal: Calibration,
) -> Result<Vec<Record>, N42Error> {
    let doc = roxmltree::Document::parse(text).map_err(|e| N42Error::Xml(e.to_string()))?;
    let root = doc.root_element();
    if root.tag_name().name() != "RadInstrumentData" {
        return Err(element_error(
            &doc,
            root,
            "the root element must be <RadInstrumentData> (N42-2011 or later)",
        ));
    }
    let mut gamma: Vec<String> = Vec::new();
    for d in root
        .children()
        .filter(|c| c.tag_name().name() == "RadDetectorInformation")
    {
        let id: String = attr(&doc, d, "id")?;
        let cat = child(d, "RadDetectorCategoryCode")
            .and_then(|c| c.text())
            .unwrap_or("")
            .trim();
        if cat.eq_ignore_ascii_case("gamma") {
            gamma.push(id);
        }
    }
    let mut out = Vec::new();
    let mut next_seq: BTreeMap<u32, u64> = BTreeMap::new();
    for m in root
        .children()
        .filter(|c| c.tag_name().name() == "RadMeasurement")
    {
        let exact = m.children().find(|c| {
            c.tag_name().name() == "Record" && c.tag_name().namespace() == Some(RADSURF_NS)
        });
        let r = match exact {
            Some(e) => Record {
                origin: attr(&doc, e, "origin")?,
                seq: attr(&doc, e, "seq")?,
                t0: attr(&doc, e, "t0")?,
                t1: attr(&doc, e, "t1")?,
                p0: [attr(&doc, e, "x0")?, attr(&doc, e, "y0")?],
                p1: [attr(&doc, e, "x1")?, attr(&doc, e, "y1")?],
                counts: attr(&doc, e, "counts")?,
                chi: attr(&doc, e, "chi")?,
                standoff_m: attr(&doc, e, "standoff_m")?,
                background_cps: attr(&doc, e, "background_cps")?,
            },
            None => foreign(&doc, m, &gamma, frame, start_unix_s, cal, &mut next_seq)?,
        };
        r.validate()
            .map_err(|e| element_error(&doc, m, e.to_string()))?;
        out.push(r);
    }
    let mut seen = std::collections::HashSet::new();
    for r in &out {
        if !seen.insert(r.key()) {
            return Err(N42Error::Xml(format!(
                "origin {} sequence {} appears twice",
                r.origin, r.seq
            )));
        }
    }
    Ok(out)
}

fn foreign(
    doc: &roxmltree::Document,
    m: Node,
    gamma: &[String],
    frame: &Frame,
    start_unix_s: i64,
    cal: Calibration,
    next_seq: &mut BTreeMap<u32, u64>,
) -> Result<Record, N42Error> {
    let start = text_of(doc, m, "StartDateTime")?;
    let (s, frac) =
        parse_datetime(&start).map_err(|e| element_error(doc, m, format!("StartDateTime: {e}")))?;
    let real = text_of(doc, m, "RealTimeDuration")?;
    let dur = parse_duration(&real)
        .map_err(|e| element_error(doc, m, format!("RealTimeDuration: {e}")))?;
    // Counts: a gamma detector's GrossCounts, else its Spectrum's channels.
    let mut counts = None;
    let mut det = None;
    for g in m
        .children()
        .filter(|c| c.tag_name().name() == "GrossCounts")
    {
        let d = g.attribute("radDetectorInformationReference").unwrap_or("");
        if gamma.iter().any(|x| x == d) {
            let c = text_of(doc, g, "CountData")?;
            *counts.get_or_insert(0) += counts_of(doc, g, &c, false)?;
            det.get_or_insert(d.to_string());
        }
    }
    if counts.is_none() {
        for sp in m.children().filter(|c| c.tag_name().name() == "Spectrum") {
            let d = sp
                .attribute("radDetectorInformationReference")
                .unwrap_or("");
            if gamma.iter().any(|x| x == d) {
                let cd = child(sp, "ChannelData")
                    .ok_or_else(|| element_error(doc, sp, "no <ChannelData>"))?;
                let cz = cd.attribute("compressionCode") == Some("CountedZeroes");
                *counts.get_or_insert(0) += counts_of(doc, cd, cd.text().unwrap_or(""), cz)?;
                det.get_or_insert(d.to_string());
            }
        }
    }
    let counts = counts
        .ok_or_else(|| element_error(doc, m, "no gross counts or spectrum of a gamma detector"))?;
    let det = det.unwrap_or_default();
    let gp = m
        .descendants()
        .find(|c| c.tag_name().name() == "GeographicPoint")
        .ok_or_else(|| {
            element_error(
                doc,
                m,
                "no <GeographicPoint>: the measurement has no position",
            )
        })?;
    let num = |name: &str| -> Result<f64, N42Error> {
        let t = text_of(doc, gp, name)?;
        t.parse::<f64>()
            .map_err(|_| element_error(doc, gp, format!("{name} `{t}` is not a number")))
    };
    let (lat, lon) = (num("LatitudeValue")?, num("LongitudeValue")?);
    let p = frame
        .from_latlon(lat, lon)
        .map_err(|e| element_error(doc, gp, e.to_string()))?;
    let k = gamma.iter().position(|x| *x == det).unwrap_or(0) as u32;
    let origin = FOREIGN_ORIGIN_BASE + k;
    let seq = next_seq.entry(origin).or_insert(0);
    let t0 = (s - start_unix_s) as f64 + frac;
    let r = crate::stationary(origin, *seq, t0, dur, p, counts, cal);
    *seq += 1;
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cal() -> Calibration {
        Calibration {
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        }
    }

    fn records() -> Vec<Record> {
        (0..5)
            .map(|k| Record {
                origin: 1 + k % 2,
                seq: u64::from(k / 2),
                t0: f64::from(k) * 1.1 + 0.1,
                t1: f64::from(k) * 1.1 + 1.2,
                p0: [5.0 + 0.1 * f64::from(k), 5.0],
                p1: [5.3 + 0.1 * f64::from(k), 5.1],
                counts: 3 + u64::from(k),
                chi: 1.0,
                standoff_m: 0.5,
                background_cps: 2.0,
            })
            .collect()
    }

    fn frame() -> Frame {
        Frame::new(35.0844, -106.6504, 90.0).unwrap()
    }

    #[test]
    fn our_file_reads_back_to_the_same_records() {
        let rs = records();
        let src = [FoundSource {
            position: [30.0, 70.0],
            activity: 400.0,
            position_sd: [0.1, 0.1],
            activity_sd: 8.0,
        }];
        let e = Export {
            name: "t & co",
            start_unix_s: 1_765_702_800,
            records: &rs,
            sources: &src,
        };
        let text = export(&frame(), &e).unwrap();
        assert!(text.contains("<NuclideAnalysisResults>"));
        assert!(roxmltree::Document::parse(&text).is_ok());
        let mut back = import(&text, &frame(), 0, cal()).unwrap();
        back.sort_by_key(|r| (r.origin, r.seq));
        let mut want = rs.clone();
        want.sort_by_key(|r| (r.origin, r.seq));
        assert_eq!(back, want);
        assert_eq!(export(&frame(), &e).unwrap(), text, "deterministic");
    }

    #[test]
    fn a_foreign_file_is_read_from_its_standard_elements() {
        // Shaped as SpecUtils writes N42-2012: a spectrum with counted zeroes, no GrossCounts.
        let (lat, lon) = frame().to_latlon(Point::new(12.0, 34.0)).unwrap();
        let text = format!(
            r#"<?xml version="1.0"?>
<RadInstrumentData xmlns="http://physics.nist.gov/N42/2011/N42">
  <RadInstrumentInformation id="i"><RadInstrumentManufacturerName>x</RadInstrumentManufacturerName></RadInstrumentInformation>
  <RadDetectorInformation id="det"><RadDetectorCategoryCode>Gamma</RadDetectorCategoryCode><RadDetectorKindCode>NaI</RadDetectorKindCode></RadDetectorInformation>
  <RadMeasurement id="Sample1">
    <StartDateTime>2026-12-14T09:00:10.5Z</StartDateTime>
    <RealTimeDuration>PT2.000000S</RealTimeDuration>
    <Spectrum radDetectorInformationReference="det" energyCalibrationReference="e">
      <LiveTimeDuration>PT2S</LiveTimeDuration>
      <ChannelData compressionCode="CountedZeroes">5 0 3 7 1</ChannelData>
    </Spectrum>
    <RadInstrumentState><StateVector><GeographicPoint><LatitudeValue>{lat}</LatitudeValue><LongitudeValue>{lon}</LongitudeValue></GeographicPoint></StateVector></RadInstrumentState>
  </RadMeasurement>
</RadInstrumentData>"#
        );
        let start = radsurf_math::civil::parse_datetime("2026-12-14T09:00:00Z")
            .unwrap()
            .0;
        let r = import(&text, &frame(), start, cal()).unwrap();
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].counts, 13);
        assert_eq!((r[0].t0, r[0].t1), (10.5, 12.5));
        assert!((r[0].p0[0] - 12.0).abs() < 1e-6 && (r[0].p0[1] - 34.0).abs() < 1e-6);
        assert_eq!(r[0].origin, FOREIGN_ORIGIN_BASE);
    }

    #[test]
    fn malformed_files_name_the_element_and_return_nothing() {
        let good = export(
            &frame(),
            &Export {
                name: "t",
                start_unix_s: 0,
                records: &records(),
                sources: &[],
            },
        )
        .unwrap();
        let cases = [
            (
                good.replacen("counts=\"3\"", "counts=\"three\"", 1),
                "Record",
            ),
            (
                good.replacen("t1=\"1.2\"", "t1=\"0.0\"", 1),
                "RadMeasurement id=\"R1-0\"",
            ),
            (
                good.replacen(
                    "<radsurf:Record origin=\"1\" seq=\"0\"",
                    "<radsurf:Record origin=\"1\" seq=\"1\"",
                    1,
                ),
                "twice",
            ),
            (good.replacen("</RadInstrumentData>", "", 1), "not XML"),
            ("<Other/>".to_string(), "RadInstrumentData"),
        ];
        for (text, what) in cases {
            let e = import(&text, &frame(), 0, cal()).unwrap_err().to_string();
            assert!(e.contains(what), "{what}: {e}");
        }
        // A foreign measurement without a position.
        let text = r#"<RadInstrumentData xmlns="http://physics.nist.gov/N42/2011/N42">
<RadDetectorInformation id="d"><RadDetectorCategoryCode>Gamma</RadDetectorCategoryCode></RadDetectorInformation>
<RadMeasurement id="M1"><StartDateTime>2026-12-14T09:00:00Z</StartDateTime><RealTimeDuration>PT1S</RealTimeDuration>
<GrossCounts radDetectorInformationReference="d"><LiveTimeDuration>PT1S</LiveTimeDuration><CountData>4</CountData></GrossCounts>
</RadMeasurement></RadInstrumentData>"#;
        let e = import(text, &frame(), 0, cal()).unwrap_err().to_string();
        assert!(
            e.contains("line 3")
                && e.contains("RadMeasurement id=\"M1\"")
                && e.contains("GeographicPoint"),
            "{e}"
        );
        let bad_time = text.replace("2026-12-14T09:00:00Z", "noon");
        let e = import(&bad_time, &frame(), 0, cal())
            .unwrap_err()
            .to_string();
        assert!(e.contains("StartDateTime"), "{e}");
    }
}
