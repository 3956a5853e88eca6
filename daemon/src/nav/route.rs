//! The route the robot follows: [`Route`], a checked list of [`Waypoint`]s, and its loading
//! from a GPX document ([`Route::from_gpx`]), the payload of `route load` on the control
//! service ([`umbra_msg::control`]).
//!
//! # Which GPX documents are routes
//!
//! GPX 1.0 and 1.1 as GPS units (Garmin eTrex, GPSMAP, Montana, BaseCamp exports) and planners
//! (OpenCPN, QGIS, gpsbabel, web route planners and converters) write them: with or without an
//! XML declaration, with or without the GPX namespace, a UTF-8 byte order mark or not.
//!
//! - **Which list becomes the route.** The document's route (`<rte>`) if it has one; else its
//!   track (`<trk>`, its segments in order, one after the other); else its waypoints (`<wpt>`,
//!   in file order). A document with more than one route, or with no route and more than one
//!   track, is refused: umbra follows one list, and guessing which would send the robot down
//!   the wrong one. A route or track without points is refused, not skipped.
//! - **Points.** Each `<rtept>`, `<trkpt>` or `<wpt>` becomes a waypoint with its `lat` and
//!   `lon` and its `<name>` (empty without one). GPX has no arrival radius, so
//!   [`Waypoint::radius_m`] is `None`: guidance applies its default. In a track, a point at
//!   the same latitude and longitude as the one before it is dropped (units repeat the fix
//!   while paused, and a new segment often starts where the last one ended); route points and
//!   waypoints are kept as written.
//! - **Everything else is ignored**: `<metadata>`, times, elevations, symbols, links, every
//!   `<extensions>` (Garmin's `gpxx:RoutePointExtension` and its `gpxx:rpt` shaping points
//!   are how BaseCamp draws the road between two route points, not points to drive to), and,
//!   as GPX 1.0 allows, elements of other namespaces anywhere (`<groundspeak:cache>`).
//! - **Text.** The document must be UTF-8 (a byte order mark is allowed); it is read as UTF-8
//!   whatever its XML declaration says. Entities (`&amp;`, `&#233;`) and CDATA in names are
//!   decoded. A name's whitespace is normalised and it is cut to fit the bus
//!   ([`Route::new`]).
//! - **Bounds.** At most [`MAX_REQUEST_BYTES`] bytes (what the control service reads) and
//!   [`MAX_ROUTE_WAYPOINTS`] points (counted after dropping repeated track points); latitude
//!   in -90..=90 and longitude in -180..=180 degrees, both finite decimals (GPX itself says
//!   lon < 180; 180 is the same meridian as -180 and is taken).
//! - **Versions.** `version="1.0"` or `"1.1"`; a document without `version` is read as GPX
//!   too, one with another version is refused.
//!
//! Whatever is refused comes back as a [`RouteError`] with the line it is on (from 1)
//! whenever the document has one:
//!
//! | refusal | line |
//! | --- | --- |
//! | not UTF-8 | the first byte that is not (UTF-16: line 1) |
//! | empty, not XML, XML syntax error | the parser's position; an element left open is named with the line it opened on |
//! | not GPX (`<kml>`, `<html>`), another GPX version | the root element |
//! | a point without `lat`/`lon`, not a number, out of range | the point's start tag; the message names it by kind and number from 1 in its list (`rtept 3: latitude 91.5 is outside -90..90`) |
//! | more than one route, or tracks and no route | the second `<rte>` / `<trk>` |
//! | a route or track without points | its `<rte>` / `<trk>` |
//! | no route, track or waypoint | the `<gpx>` element |
//! | more than [`MAX_ROUTE_WAYPOINTS`] points | the first point past the bound |
//! | more than [`MAX_REQUEST_BYTES`] bytes | none |
//!
//! The document is parsed with xml-rs, the XML parser of the `gpx` crate, directly: the `gpx`
//! crate refuses documents the units and planners above write (GPX 1.0 `<course>` and `<url>`,
//! GPX 1.1 `<magvar>`, `<extensions>` in a `<trkseg>`, foreign elements in GPX 1.0, an empty
//! `<name>`, `lon="180"`) and keeps no position for any error.

use std::fmt;

use serde::{Deserialize, Serialize};
use umbra_msg::control::{MAX_REQUEST_BYTES, MAX_ROUTE_WAYPOINTS};
use umbra_msg::WAYPOINT_NAME_BYTES;
use xml::common::{Position, TextPosition};
use xml::name::OwnedName;
use xml::reader::{ErrorKind, EventReader, ParserConfig, XmlEvent};

/// One waypoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Waypoint {
    /// The name, empty when it has none. In a [`Route`]: whitespace runs are one space, and
    /// it is at most [`WAYPOINT_NAME_BYTES`] bytes, cut at a character boundary.
    pub name: String,
    /// Latitude, degrees, WGS84, -90..=90.
    pub lat_deg: f64,
    /// Longitude, degrees, WGS84, -180..=180.
    pub lon_deg: f64,
    /// Arrival radius, m, finite and > 0; `None`: guidance's default.
    pub radius_m: Option<f64>,
}

/// A non-empty list of at most [`MAX_ROUTE_WAYPOINTS`] valid waypoints. Deserializing one
/// checks it as [`Route::new`] does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "UncheckedRoute")]
pub struct Route {
    waypoints: Vec<Waypoint>,
}

/// A route as serialized, before [`Route::new`] checks it.
#[derive(Deserialize)]
struct UncheckedRoute {
    waypoints: Vec<Waypoint>,
}

impl TryFrom<UncheckedRoute> for Route {
    type Error = RouteError;

    fn try_from(route: UncheckedRoute) -> Result<Self, RouteError> {
        Route::new(route.waypoints)
    }
}

/// Why a document or list is not a route. `line` (from 1) says where, when known.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RouteError {
    /// The line of the document the error is on, from 1; `None` for a list of waypoints
    /// ([`Route::new`]) and for a document refused as a whole (too large).
    pub line: Option<u32>,
    /// What is wrong, for people; without the line.
    pub message: String,
}

impl RouteError {
    fn new(line: Option<u32>, message: impl Into<String>) -> Self {
        Self {
            line,
            message: message.into(),
        }
    }

    fn at(line: u32, message: impl Into<String>) -> Self {
        Self::new(Some(line), message)
    }
}

/// `line 12: message`, or `message` when the line is not known.
impl fmt::Display for RouteError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "line {line}: {}", self.message),
            None => f.write_str(&self.message),
        }
    }
}

impl std::error::Error for RouteError {}

impl Route {
    /// Checks `waypoints` and makes them a route: at least one and at most
    /// [`MAX_ROUTE_WAYPOINTS`], each with a finite latitude in -90..=90 and longitude in
    /// -180..=180, and a radius, when given, finite and > 0. Errors name the waypoint from 1
    /// and have no line.
    ///
    /// Names are normalised to what the bus carries: runs of whitespace and control
    /// characters become one space, leading and trailing ones are dropped, and the name is cut
    /// to [`WAYPOINT_NAME_BYTES`] bytes at a character boundary
    /// ([`umbra_msg::set_fixed_str`] fills the whole field, so `route show` lists exactly this
    /// name).
    pub fn new(mut waypoints: Vec<Waypoint>) -> Result<Route, RouteError> {
        if waypoints.is_empty() {
            return Err(RouteError::new(None, "a route needs at least one waypoint"));
        }
        if waypoints.len() > MAX_ROUTE_WAYPOINTS {
            return Err(RouteError::new(
                None,
                format!(
                    "{} waypoints: a route has at most {MAX_ROUTE_WAYPOINTS}",
                    waypoints.len()
                ),
            ));
        }
        for (i, waypoint) in waypoints.iter_mut().enumerate() {
            check_waypoint(waypoint)
                .map_err(|m| RouteError::new(None, format!("waypoint {}: {m}", i + 1)))?;
            waypoint.name = waypoint_name(&waypoint.name);
        }
        Ok(Route { waypoints })
    }

    /// Reads the route of a GPX document, by the rules of the [module](self) documentation.
    /// Never panics, whatever the bytes.
    pub fn from_gpx(document: &[u8]) -> Result<Route, RouteError> {
        read_gpx(document)?.into_route()
    }

    /// The waypoints, in order.
    pub fn waypoints(&self) -> &[Waypoint] {
        &self.waypoints
    }

    /// How many waypoints the route has, at least 1.
    pub fn len(&self) -> usize {
        self.waypoints.len()
    }

    /// Always false: a route has at least one waypoint.
    pub fn is_empty(&self) -> bool {
        self.waypoints.is_empty()
    }
}

/// What is wrong with a waypoint's numbers, if anything.
fn check_waypoint(waypoint: &Waypoint) -> Result<(), String> {
    check_axis(Axis::Latitude, waypoint.lat_deg, waypoint.lat_deg)?;
    check_axis(Axis::Longitude, waypoint.lon_deg, waypoint.lon_deg)?;
    match waypoint.radius_m {
        Some(r) if !(r.is_finite() && r > 0.0) => {
            Err(format!("radius {r} m is not a positive distance"))
        }
        _ => Ok(()),
    }
}

#[derive(Debug, Clone, Copy)]
enum Axis {
    Latitude,
    Longitude,
}

impl Axis {
    fn name(self) -> &'static str {
        match self {
            Axis::Latitude => "latitude",
            Axis::Longitude => "longitude",
        }
    }

    /// The GPX attribute.
    fn attribute(self) -> &'static str {
        match self {
            Axis::Latitude => "lat",
            Axis::Longitude => "lon",
        }
    }

    fn limit_deg(self) -> f64 {
        match self {
            Axis::Latitude => 90.0,
            Axis::Longitude => 180.0,
        }
    }
}

/// What is wrong with `value` on `axis`, shown to the user as `shown`.
fn check_axis(axis: Axis, value: f64, shown: impl fmt::Display) -> Result<(), String> {
    let limit = axis.limit_deg();
    if !value.is_finite() {
        Err(format!("{} {shown} is not a finite number", axis.name()))
    } else if value.abs() > limit {
        Err(format!(
            "{} {shown} is outside -{limit}..{limit}",
            axis.name()
        ))
    } else {
        Ok(())
    }
}

/// `raw` as a waypoint name: whitespace and control runs as one space, trimmed, cut to
/// [`WAYPOINT_NAME_BYTES`] bytes at a character boundary. Normalising a result again leaves
/// it as it is.
fn waypoint_name(raw: &str) -> String {
    let mut name = String::new();
    for word in raw
        .split(|c: char| c.is_whitespace() || c.is_control())
        .filter(|word| !word.is_empty())
    {
        if !name.is_empty() {
            name.push(' ');
        }
        name.push_str(word);
        if name.len() >= WAYPOINT_NAME_BYTES {
            break;
        }
    }
    let mut end = name.len().min(WAYPOINT_NAME_BYTES);
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    name.truncate(end);
    name.truncate(name.trim_end().len());
    name
}

/// The three lists of a GPX document that can become a route.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum List {
    Route,
    Track,
    Waypoints,
}

impl List {
    /// The point element, as messages name it.
    fn point(self) -> &'static str {
        match self {
            List::Route => "rtept",
            List::Track => "trkpt",
            List::Waypoints => "wpt",
        }
    }
}

/// A point element as the document has it, before it is checked.
#[derive(Debug)]
struct RawPoint {
    /// The line of its start tag.
    line: u32,
    lat: Option<String>,
    lon: Option<String>,
    name: String,
}

/// What a GPX document holds that can become a route.
#[derive(Debug, Default)]
struct GpxLists {
    /// The line of the `<gpx>` element.
    gpx_line: u32,
    /// The line of each `<rte>`.
    routes: Vec<u32>,
    /// The line of each `<trk>`.
    tracks: Vec<u32>,
    /// The points of the first `<rte>`.
    route: Vec<RawPoint>,
    /// The points of the first `<trk>`, all segments.
    track: Vec<RawPoint>,
    /// Every `<wpt>`.
    waypoints: Vec<RawPoint>,
}

impl GpxLists {
    fn list_mut(&mut self, list: List) -> &mut Vec<RawPoint> {
        match list {
            List::Route => &mut self.route,
            List::Track => &mut self.track,
            List::Waypoints => &mut self.waypoints,
        }
    }

    /// Chooses the list, checks its points and makes it the route.
    fn into_route(self) -> Result<Route, RouteError> {
        let (list, points) = if let Some(&first) = self.routes.first() {
            if let Some(&second) = self.routes.get(1) {
                return Err(RouteError::at(
                    second,
                    format!(
                        "the document has {} routes (<rte>); umbra follows one: keep one \
                         route in the file",
                        self.routes.len()
                    ),
                ));
            }
            if self.route.is_empty() {
                return Err(RouteError::at(first, "the route (<rte>) has no points"));
            }
            (List::Route, self.route)
        } else if let Some(&first) = self.tracks.first() {
            if let Some(&second) = self.tracks.get(1) {
                return Err(RouteError::at(
                    second,
                    format!(
                        "the document has {} tracks (<trk>) and no route; umbra follows one: \
                         keep one track in the file",
                        self.tracks.len()
                    ),
                ));
            }
            if self.track.is_empty() {
                return Err(RouteError::at(first, "the track (<trk>) has no points"));
            }
            (List::Track, self.track)
        } else if !self.waypoints.is_empty() {
            (List::Waypoints, self.waypoints)
        } else {
            return Err(RouteError::at(
                self.gpx_line,
                "no route, track or waypoint in the document",
            ));
        };

        let mut waypoints: Vec<Waypoint> = Vec::with_capacity(points.len());
        let mut lines: Vec<u32> = Vec::with_capacity(points.len());
        for (i, point) in points.into_iter().enumerate() {
            let what =
                |m: String| RouteError::at(point.line, format!("{} {}: {m}", list.point(), i + 1));
            let lat_deg = coordinate(Axis::Latitude, point.lat.as_deref()).map_err(what)?;
            let lon_deg = coordinate(Axis::Longitude, point.lon.as_deref()).map_err(what)?;
            let repeated = list == List::Track
                && waypoints
                    .last()
                    .is_some_and(|w| w.lat_deg == lat_deg && w.lon_deg == lon_deg);
            if !repeated {
                waypoints.push(Waypoint {
                    name: point.name,
                    lat_deg,
                    lon_deg,
                    radius_m: None,
                });
                lines.push(point.line);
            }
        }
        if let Some(&line) = lines.get(MAX_ROUTE_WAYPOINTS) {
            let count = waypoints.len();
            let what = match list {
                List::Route => format!("the route has {count} points"),
                List::Track => format!("the track has {count} points (repeated ones dropped)"),
                List::Waypoints => format!("the document has {count} waypoints (<wpt>)"),
            };
            return Err(RouteError::at(
                line,
                format!("{what}; umbra follows at most {MAX_ROUTE_WAYPOINTS}"),
            ));
        }
        // Every point is checked and the count is bounded: this only normalises the names.
        Route::new(waypoints)
    }
}

/// A point's `lat` or `lon` attribute as degrees.
fn coordinate(axis: Axis, text: Option<&str>) -> Result<f64, String> {
    let Some(text) = text else {
        return Err(format!("no {} attribute", axis.attribute()));
    };
    let text = text.trim();
    let value: f64 = text
        .parse()
        .map_err(|_| format!("{} {text:?} is not a number", axis.name()))?;
    check_axis(axis, value, text)?;
    Ok(value)
}

/// What an open element is to the reader.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Frame {
    Gpx,
    Rte,
    Trk,
    Trkseg,
    /// A point of the list (the first route's or track's, or a waypoint).
    Point(List),
    /// The `<name>` of the last point of the list.
    Name(List),
    /// Anything else, and everything in it: skipped.
    Other,
}

/// An open element.
struct Open {
    frame: Frame,
    /// As written, `prefix:name`, for messages.
    name: String,
    line: u32,
}

/// The line (from 1) of an xml-rs position (rows from 0).
fn line_of(position: TextPosition) -> u32 {
    u32::try_from(position.row.saturating_add(1)).unwrap_or(u32::MAX)
}

/// The 1-based line of byte `offset` of `document`.
fn line_at(document: &[u8], offset: usize) -> u32 {
    let newlines = document
        .get(..offset)
        .unwrap_or(document)
        .iter()
        .filter(|&&b| b == b'\n')
        .count();
    u32::try_from(newlines.saturating_add(1)).unwrap_or(u32::MAX)
}

fn qualified(name: &OwnedName) -> String {
    match &name.prefix {
        Some(prefix) => format!("{prefix}:{}", name.local_name),
        None => name.local_name.clone(),
    }
}

/// The value of the attribute `local` (no prefix), if the element has it.
fn attribute(attributes: &[xml::attribute::OwnedAttribute], local: &str) -> Option<String> {
    attributes
        .iter()
        .find(|a| a.name.prefix.is_none() && a.name.local_name == local)
        .map(|a| a.value.clone())
}

/// Reads the lists of a GPX document, refusing what is not UTF-8, XML or GPX.
fn read_gpx(document: &[u8]) -> Result<GpxLists, RouteError> {
    if document.len() > MAX_REQUEST_BYTES {
        return Err(RouteError::new(
            None,
            format!(
                "the document is {} bytes; umbra reads GPX documents of at most \
                 {MAX_REQUEST_BYTES} bytes",
                document.len()
            ),
        ));
    }
    // xml-rs, told the encoding, takes a byte order mark for text.
    let document = document.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(document);
    if document.starts_with(&[0xFF, 0xFE]) || document.starts_with(&[0xFE, 0xFF]) {
        return Err(RouteError::at(
            1,
            "not UTF-8: the document is UTF-16; save it as UTF-8",
        ));
    }
    if let Err(e) = std::str::from_utf8(document) {
        let at = e.valid_up_to();
        let byte = document.get(at).copied().unwrap_or(0);
        return Err(RouteError::at(
            line_at(document, at),
            format!("not UTF-8: byte 0x{byte:02X} is not UTF-8 text; save the document as UTF-8"),
        ));
    }
    if document.iter().all(u8::is_ascii_whitespace) {
        return Err(RouteError::at(1, "the document is empty"));
    }

    let config = ParserConfig::new()
        .cdata_to_characters(true)
        .ignore_comments(true)
        .override_encoding(Some(xml::Encoding::Utf8))
        .ignore_invalid_encoding_declarations(true)
        .allow_multiple_root_elements(false);
    let mut reader = EventReader::new_with_config(document, config);
    let mut lists = GpxLists::default();
    let mut stack: Vec<Open> = Vec::new();
    let mut root_seen = false;
    // Elements in the root's namespace are GPX's; others are extensions.
    let mut gpx_namespace: Option<String> = None;
    loop {
        let event = match reader.next() {
            Ok(event) => event,
            Err(e) => return Err(xml_error(&e, &stack, root_seen)),
        };
        let line = line_of(reader.position());
        match event {
            XmlEvent::StartElement {
                name, attributes, ..
            } => {
                let frame = match stack.last() {
                    None => {
                        if name.local_name != "gpx" {
                            return Err(RouteError::at(
                                line,
                                format!(
                                    "not a GPX document: the root element is <{}>",
                                    qualified(&name)
                                ),
                            ));
                        }
                        if let Some(version) = attribute(&attributes, "version") {
                            let version = version.trim();
                            if version != "1.0" && version != "1.1" {
                                return Err(RouteError::at(
                                    line,
                                    format!(
                                        "GPX version {version:?} is not supported; umbra reads \
                                         GPX 1.0 and 1.1"
                                    ),
                                ));
                            }
                        }
                        root_seen = true;
                        lists.gpx_line = line;
                        gpx_namespace.clone_from(&name.namespace);
                        Frame::Gpx
                    }
                    Some(_) if name.namespace != gpx_namespace => Frame::Other,
                    Some(parent) => match (parent.frame, name.local_name.as_str()) {
                        (Frame::Gpx, "rte") => {
                            lists.routes.push(line);
                            Frame::Rte
                        }
                        (Frame::Gpx, "trk") => {
                            lists.tracks.push(line);
                            Frame::Trk
                        }
                        (Frame::Gpx, "wpt") => {
                            add_point(&mut lists, List::Waypoints, line, &attributes)
                        }
                        (Frame::Rte, "rtept") if lists.routes.len() == 1 => {
                            add_point(&mut lists, List::Route, line, &attributes)
                        }
                        (Frame::Trk, "trkseg") => Frame::Trkseg,
                        (Frame::Trkseg, "trkpt") if lists.tracks.len() == 1 => {
                            add_point(&mut lists, List::Track, line, &attributes)
                        }
                        (Frame::Point(list), "name") => {
                            // The last <name> counts, should a point have two.
                            if let Some(point) = lists.list_mut(list).last_mut() {
                                point.name.clear();
                            }
                            Frame::Name(list)
                        }
                        _ => Frame::Other,
                    },
                };
                stack.push(Open {
                    frame,
                    name: qualified(&name),
                    line,
                });
            }
            XmlEvent::EndElement { .. } => {
                stack.pop();
            }
            XmlEvent::Characters(text) | XmlEvent::Whitespace(text) | XmlEvent::CData(text) => {
                if let Some(Open {
                    frame: Frame::Name(list),
                    ..
                }) = stack.last()
                {
                    if let Some(point) = lists.list_mut(*list).last_mut() {
                        point.name.push_str(&text);
                    }
                }
            }
            XmlEvent::EndDocument => return Ok(lists),
            _ => {}
        }
    }
}

/// Adds a point of `list` at `line` with its attributes.
fn add_point(
    lists: &mut GpxLists,
    list: List,
    line: u32,
    attributes: &[xml::attribute::OwnedAttribute],
) -> Frame {
    lists.list_mut(list).push(RawPoint {
        line,
        lat: attribute(attributes, "lat"),
        lon: attribute(attributes, "lon"),
        name: String::new(),
    });
    Frame::Point(list)
}

/// An XML syntax error as a route error, at the parser's position, with the open element it
/// concerns when that is clear.
fn xml_error(e: &xml::reader::Error, stack: &[Open], root_seen: bool) -> RouteError {
    let line = line_of(e.position());
    let text = e.msg();
    let ends = matches!(e.kind(), ErrorKind::UnexpectedEof)
        || text.starts_with("Unexpected end of stream");
    if !root_seen {
        return if ends && stack.is_empty() && text.contains("no root element") {
            RouteError::at(line, "not a GPX document: it has no XML element")
        } else if ends {
            RouteError::at(
                line,
                "the document ends before its first element is complete",
            )
        } else {
            RouteError::at(line, format!("not a GPX document (not XML: {text})"))
        };
    }
    let Some(open) = stack.last() else {
        return RouteError::at(
            line,
            format!("XML syntax error after the <gpx> element: {text}"),
        );
    };
    if ends {
        return RouteError::at(
            line,
            format!(
                "the document ends inside <{}> (line {}): it is cut short, or an element is not \
                 closed",
                open.name, open.line
            ),
        );
    }
    // xml-rs: "Unexpected closing tag: FOUND != EXPECTED", FOUND with its namespace in braces.
    if let Some((found, _)) = text
        .strip_prefix("Unexpected closing tag: ")
        .and_then(|rest| rest.split_once(" != "))
    {
        let found = match found.strip_prefix('{').and_then(|f| f.split_once('}')) {
            Some((_namespace, name)) => name,
            None => found,
        };
        return RouteError::at(
            line,
            format!(
                "<{}> (line {}) is not closed before </{found}>",
                open.name, open.line
            ),
        );
    }
    RouteError::at(line, format!("XML syntax error: {text}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASECAMP_ROUTE: &[u8] = include_bytes!("../../tests/data/gpx/basecamp_route.gpx");
    const ETREX_TRACK: &[u8] = include_bytes!("../../tests/data/gpx/etrex_track.gpx");
    const WAYPOINTS: &[u8] = include_bytes!("../../tests/data/gpx/waypoints.gpx");
    const PLANNER_ROUTE: &[u8] = include_bytes!("../../tests/data/gpx/planner_route.gpx");
    const BROKEN_XML: &[u8] = include_bytes!("../../tests/data/gpx/broken_xml.gpx");
    const BAD_LATITUDE: &[u8] = include_bytes!("../../tests/data/gpx/bad_latitude.gpx");
    const EMPTY: &[u8] = include_bytes!("../../tests/data/gpx/empty.gpx");
    const TWO_ROUTES: &[u8] = include_bytes!("../../tests/data/gpx/two_routes.gpx");

    fn wp(name: &str, lat_deg: f64, lon_deg: f64) -> Waypoint {
        Waypoint {
            name: name.into(),
            lat_deg,
            lon_deg,
            radius_m: None,
        }
    }

    /// `(name, lat, lon)` of each waypoint.
    fn points(route: &Route) -> Vec<(&str, f64, f64)> {
        route
            .waypoints()
            .iter()
            .map(|w| (w.name.as_str(), w.lat_deg, w.lon_deg))
            .collect()
    }

    fn refusal(document: &[u8]) -> RouteError {
        match Route::from_gpx(document) {
            Ok(route) => panic!("expected a refusal, got {route:?}"),
            Err(e) => e,
        }
    }

    /// A GPX 1.1 document around `body`, which starts on line 2.
    fn gpx11(body: &str) -> String {
        format!("<gpx version=\"1.1\" creator=\"test\" xmlns=\"http://www.topografix.com/GPX/1/1\">\n{body}\n</gpx>\n")
    }

    #[test]
    fn basecamp_route_is_its_rte_without_shaping_points() {
        let route = Route::from_gpx(BASECAMP_ROUTE).unwrap();
        assert_eq!(
            points(&route),
            [
                ("Hof & Scheune", 47.389015, 8.514230),
                ("Brücke Süd", 47.390250, 8.516011),
                // 34 bytes in the file, cut to the bus field's 32.
                ("Wasserstelle am Waldrand, Ostsei", 47.392712, 8.519874),
                ("Tor", 47.391433, 8.514870),
            ]
        );
        assert_eq!(route.len(), 4);
        assert!(!route.is_empty());
        assert!(route.waypoints().iter().all(|w| w.radius_m.is_none()));
    }

    #[test]
    fn etrex_track_joins_segments_and_drops_repeated_points() {
        let route = Route::from_gpx(ETREX_TRACK).unwrap();
        // 7 trkpt in two segments: the pause repeat in the first and the second segment's
        // start (where the first ended) are dropped. Track points have no names.
        assert_eq!(
            points(&route),
            [
                ("", 47.3901024, 8.5152711),
                ("", 47.3902451, 8.5154923),
                ("", 47.3903817, 8.5157190),
                ("", 47.3905262, 8.5159504),
                ("", 47.3906633, 8.5161812),
            ]
        );
    }

    #[test]
    fn gpx_1_0_waypoints_in_file_order_with_foreign_elements_ignored() {
        let route = Route::from_gpx(WAYPOINTS).unwrap();
        assert_eq!(
            points(&route),
            [
                ("Brücke Süd", 47.3918, 8.5139),
                // groundspeak:name is not the waypoint's <name>.
                ("Tor & Zaun", 47.3896, 8.5182),
                ("", 47.3904, 8.516),
            ]
        );
    }

    #[test]
    fn planner_route_without_declaration_prefers_the_route_to_the_track() {
        let route = Route::from_gpx(PLANNER_ROUTE).unwrap();
        assert_eq!(
            points(&route),
            [
                ("Ladestation", 37.77493, -122.41942),
                ("", 37.775231, -122.418774),
                // A CDATA name, whitespace around it dropped.
                ("Feldrand <Nord>", 37.7757, -122.4181),
            ]
        );
    }

    #[test]
    fn unclosed_element_is_named_with_its_line() {
        let e = refusal(BROKEN_XML);
        // <rtept> of line 8 has no </rtept>; the parser notices at </rte> on line 13.
        assert_eq!(e.line, Some(13));
        assert_eq!(e.message, "<rtept> (line 8) is not closed before </rte>");
        assert_eq!(
            e.to_string(),
            "line 13: <rtept> (line 8) is not closed before </rte>"
        );
    }

    #[test]
    fn bad_latitude_names_the_point_and_its_line() {
        let e = refusal(BAD_LATITUDE);
        // The commented-out <rtept> on line 5 is not a point; the third starts on line 13.
        assert_eq!(e.line, Some(13));
        assert_eq!(e.message, "rtept 3: latitude 91.5 is outside -90..90");
    }

    #[test]
    fn empty_document_points_at_the_gpx_element() {
        let e = refusal(EMPTY);
        assert_eq!(e.line, Some(2));
        assert_eq!(e.message, "no route, track or waypoint in the document");
    }

    #[test]
    fn two_routes_are_refused_at_the_second() {
        let e = refusal(TWO_ROUTES);
        assert_eq!(e.line, Some(8));
        assert_eq!(
            e.message,
            "the document has 2 routes (<rte>); umbra follows one: keep one route in the file"
        );
    }

    #[test]
    fn two_tracks_without_a_route_are_refused_at_the_second() {
        let doc = gpx11(
            "<trk><trkseg><trkpt lat=\"1\" lon=\"2\"/></trkseg></trk>\n\
             <trk><trkseg><trkpt lat=\"1\" lon=\"3\"/></trkseg></trk>\n\
             <trk/>",
        );
        let e = refusal(doc.as_bytes());
        assert_eq!(e.line, Some(3));
        assert!(e
            .message
            .starts_with("the document has 3 tracks (<trk>) and no route"));
        // With a route, the tracks do not matter.
        let doc = gpx11(
            "<trk><trkseg><trkpt lat=\"1\" lon=\"2\"/></trkseg></trk>\n\
             <trk><trkseg><trkpt lat=\"1\" lon=\"3\"/></trkseg></trk>\n\
             <rte><rtept lat=\"4\" lon=\"5\"/></rte>",
        );
        let route = Route::from_gpx(doc.as_bytes()).unwrap();
        assert_eq!(points(&route), [("", 4.0, 5.0)]);
    }

    #[test]
    fn empty_route_or_track_is_refused_at_its_line() {
        let e = refusal(gpx11("<wpt lat=\"1\" lon=\"2\"/>\n<rte><name>x</name></rte>").as_bytes());
        assert_eq!(e, RouteError::at(3, "the route (<rte>) has no points"));
        let e = refusal(gpx11("\n<trk><trkseg/></trk>").as_bytes());
        assert_eq!(e, RouteError::at(3, "the track (<trk>) has no points"));
    }

    #[test]
    fn point_errors_name_the_point() {
        let cases = [
            ("<wpt lon=\"2\"/>", "wpt 1: no lat attribute"),
            ("<wpt lat=\"1\"/>", "wpt 1: no lon attribute"),
            ("<wpt lat=\"1\" lon=\"2,5\"/>", "wpt 1: longitude \"2,5\" is not a number"),
            ("<wpt lat=\"NaN\" lon=\"2\"/>", "wpt 1: latitude NaN is not a finite number"),
            ("<wpt lat=\"1\" lon=\"-180.5\"/>", "wpt 1: longitude -180.5 is outside -180..180"),
            (
                "<trk><trkseg><trkpt lat=\"1\" lon=\"2\"/>\n<trkpt lat=\"1\" lon=\"200\"/></trkseg></trk>",
                "trkpt 2: longitude 200 is outside -180..180",
            ),
        ];
        for (body, message) in cases {
            let e = refusal(gpx11(body).as_bytes());
            assert_eq!(e.message, message, "{body}");
            let expected_line = 2 + body.matches('\n').count() as u32;
            assert_eq!(e.line, Some(expected_line), "{body}");
        }
    }

    #[test]
    fn edge_coordinates_and_padded_attributes_are_taken() {
        let doc = gpx11(
            "<wpt lat=\"90\" lon=\"180\"/><wpt lat=\"-90.0\" lon=\"-180\"/>\
             <wpt lat=\" 12.5 \" lon=\"+7\"/><wpt lat=\"&#52;7\" lon=\"8\"/>",
        );
        let route = Route::from_gpx(doc.as_bytes()).unwrap();
        assert_eq!(
            points(&route),
            [
                ("", 90.0, 180.0),
                ("", -90.0, -180.0),
                ("", 12.5, 7.0),
                ("", 47.0, 8.0)
            ]
        );
    }

    #[test]
    fn too_many_points_are_refused_at_the_first_past_the_bound() {
        let wpt = "<wpt lat=\"1\" lon=\"2\"/>\n";
        let doc = gpx11(&wpt.repeat(MAX_ROUTE_WAYPOINTS));
        assert_eq!(
            Route::from_gpx(doc.as_bytes()).unwrap().len(),
            MAX_ROUTE_WAYPOINTS
        );
        let doc = gpx11(&wpt.repeat(MAX_ROUTE_WAYPOINTS + 2));
        let e = refusal(doc.as_bytes());
        // Waypoint 4097 is on line 2 + 4096.
        assert_eq!(e.line, Some(2 + MAX_ROUTE_WAYPOINTS as u32));
        assert_eq!(
            e.message,
            "the document has 4098 waypoints (<wpt>); umbra follows at most 4096"
        );
        // A track counts after dropping repeats: 5000 copies of one fix are one point.
        let same = "<trkpt lat=\"1\" lon=\"2\"/>\n".repeat(5000);
        let doc = gpx11(&format!("<trk><trkseg>\n{same}</trkseg></trk>"));
        assert_eq!(Route::from_gpx(doc.as_bytes()).unwrap().len(), 1);
    }

    #[test]
    fn documents_that_are_not_gpx_say_what_they_are() {
        let kml = b"<?xml version=\"1.0\"?>\n<kml xmlns=\"http://www.opengis.net/kml/2.2\"><Document/></kml>";
        assert_eq!(
            refusal(kml),
            RouteError::at(2, "not a GPX document: the root element is <kml>")
        );
        let html = b"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"></head></html>";
        assert_eq!(
            refusal(html),
            RouteError::at(2, "not a GPX document: the root element is <html>")
        );
        let json = refusal(b"{\"type\": \"FeatureCollection\"}");
        assert_eq!(json.line, Some(1));
        assert!(
            json.message.starts_with("not a GPX document (not XML: "),
            "{json}"
        );
        assert_eq!(refusal(b""), RouteError::at(1, "the document is empty"));
        assert_eq!(
            refusal(b" \n\t"),
            RouteError::at(1, "the document is empty")
        );
        assert_eq!(
            refusal(b"<?xml version=\"1.0\"?>\n<!-- nothing -->\n").line,
            Some(3)
        );
        assert_eq!(
            refusal(b"<gpx version=\"2.0\"></gpx>"),
            RouteError::at(
                1,
                "GPX version \"2.0\" is not supported; umbra reads GPX 1.0 and 1.1"
            )
        );
    }

    #[test]
    fn text_must_be_utf8() {
        // "Brücke" in Latin-1, on line 3.
        let latin1 = b"<?xml version=\"1.0\" encoding=\"ISO-8859-1\"?>\n<gpx version=\"1.1\">\n<wpt lat=\"1\" lon=\"2\"><name>Br\xFCcke</name></wpt></gpx>";
        assert_eq!(
            refusal(latin1),
            RouteError::at(
                3,
                "not UTF-8: byte 0xFC is not UTF-8 text; save the document as UTF-8"
            )
        );
        let utf16 = b"\xFF\xFE<\0g\0p\0x\0";
        assert_eq!(
            refusal(utf16),
            RouteError::at(1, "not UTF-8: the document is UTF-16; save it as UTF-8")
        );
        // A byte order mark, and a declaration naming another encoding for UTF-8 text.
        let doc =
            "\u{FEFF}<?xml version=\"1.0\" encoding=\"windows-1252\"?>\n<gpx version=\"1.0\">\
                   <wpt lat=\"1\" lon=\"2\"><name>Brücke Süd</name></wpt></gpx>";
        let route = Route::from_gpx(doc.as_bytes()).unwrap();
        assert_eq!(points(&route), [("Brücke Süd", 1.0, 2.0)]);
    }

    #[test]
    fn other_syntax_errors_carry_the_parser_line() {
        // Windows line ends count as one line each.
        let doc = "<gpx version=\"1.1\">\r\n<wpt lat=\"1\" lon=\"2\">\r\n<name>A &nbsp; B</name>\r\n</wpt></gpx>";
        let e = refusal(doc.as_bytes());
        assert_eq!(e.line, Some(3));
        assert!(e.message.starts_with("XML syntax error: "), "{e}");
        let e = refusal(b"<gpx version=\"1.1\">\n<wpt lat=\"1\" lon=\"2\"/>\n");
        assert_eq!(e.line, Some(3));
        assert_eq!(
            e.message,
            "the document ends inside <gpx> (line 1): it is cut short, or an element is not closed"
        );
        let e = refusal(b"<gpx version=\"1.1\"><wpt lat=\"1\" lon=\"2\"/></gpx>\n<gpx/>");
        assert_eq!(e.line, Some(2));
        assert!(
            e.message
                .starts_with("XML syntax error after the <gpx> element: "),
            "{e}"
        );
    }

    #[test]
    fn documents_over_the_request_bound_are_refused_whole() {
        let doc = vec![b' '; MAX_REQUEST_BYTES + 1];
        let e = refusal(&doc);
        assert_eq!(e.line, None);
        assert_eq!(
            e.message,
            format!(
                "the document is {} bytes; umbra reads GPX documents of at most {MAX_REQUEST_BYTES} bytes",
                MAX_REQUEST_BYTES + 1
            )
        );
    }

    #[test]
    fn no_input_panics() {
        // Every cut of a sample before its </gpx> is refused, with a line.
        for sample in [BASECAMP_ROUTE, ETREX_TRACK, PLANNER_ROUTE] {
            let end = sample.windows(6).rposition(|w| w == b"</gpx>").unwrap() + 6;
            for n in 0..sample.len() {
                match Route::from_gpx(&sample[..n]) {
                    Ok(_) => assert!(n >= end, "a cut at {n} of {end} was taken"),
                    Err(e) => assert!(e.line.is_some(), "cut at {n}: {e}"),
                }
            }
        }
        // Random bytes, and samples with random bytes overwritten.
        let mut state = 0x9E37_79B9_7F4A_7C15_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for _ in 0..300 {
            let len = (next() % 600) as usize;
            let noise: Vec<u8> = (0..len).map(|_| next() as u8).collect();
            assert!(Route::from_gpx(&noise).is_err());
            let mut mutated = PLANNER_ROUTE.to_vec();
            for _ in 0..1 + next() % 4 {
                let at = (next() as usize) % mutated.len();
                mutated[at] = next() as u8;
            }
            let _ = Route::from_gpx(&mutated);
        }
    }

    #[test]
    fn new_checks_every_waypoint() {
        assert_eq!(
            Route::new(vec![]),
            Err(RouteError::new(None, "a route needs at least one waypoint"))
        );
        let too_many = vec![wp("", 1.0, 2.0); MAX_ROUTE_WAYPOINTS + 1];
        assert_eq!(
            Route::new(too_many).unwrap_err().message,
            "4097 waypoints: a route has at most 4096"
        );
        assert_eq!(
            Route::new(vec![wp("", 1.0, 2.0); MAX_ROUTE_WAYPOINTS])
                .unwrap()
                .len(),
            4096
        );
        let cases = [
            (
                wp("", 90.5, 0.0),
                "waypoint 2: latitude 90.5 is outside -90..90",
            ),
            (
                wp("", 0.0, -181.0),
                "waypoint 2: longitude -181 is outside -180..180",
            ),
            (
                wp("", f64::NAN, 0.0),
                "waypoint 2: latitude NaN is not a finite number",
            ),
            (
                wp("", 0.0, f64::INFINITY),
                "waypoint 2: longitude inf is not a finite number",
            ),
            (
                Waypoint {
                    radius_m: Some(0.0),
                    ..wp("", 0.0, 0.0)
                },
                "waypoint 2: radius 0 m is not a positive distance",
            ),
            (
                Waypoint {
                    radius_m: Some(f64::NAN),
                    ..wp("", 0.0, 0.0)
                },
                "waypoint 2: radius NaN m is not a positive distance",
            ),
        ];
        for (bad, message) in cases {
            let e = Route::new(vec![wp("ok", 0.0, 0.0), bad]).unwrap_err();
            assert_eq!(e, RouteError::new(None, message));
            assert_eq!(e.to_string(), message);
        }
        let edges = vec![
            wp("", 90.0, 180.0),
            wp("", -90.0, -180.0),
            Waypoint {
                radius_m: Some(0.5),
                ..wp("", 0.0, 0.0)
            },
        ];
        assert_eq!(Route::new(edges.clone()).unwrap().waypoints(), edges);
    }

    #[test]
    fn names_are_normalised_and_cut_on_a_character_boundary() {
        // 31 ASCII bytes and "ü" (2 bytes) would end at byte 33: the "ü" goes.
        let name = format!("{}ü", "a".repeat(31));
        let route = Route::new(vec![wp(&name, 0.0, 0.0)]).unwrap();
        assert_eq!(route.waypoints()[0].name, "a".repeat(31));
        // 30 ASCII bytes and "ü" end at exactly 32: kept.
        let name = format!("{}ü€", "a".repeat(30));
        let route = Route::new(vec![wp(&name, 0.0, 0.0)]).unwrap();
        assert_eq!(route.waypoints()[0].name, format!("{}ü", "a".repeat(30)));
        assert_eq!(route.waypoints()[0].name.len(), WAYPOINT_NAME_BYTES);
        // "€" (3 bytes) starting at byte 30 would end at 33.
        let name = format!("{}€", "b".repeat(30));
        let route = Route::new(vec![wp(&name, 0.0, 0.0)]).unwrap();
        assert_eq!(route.waypoints()[0].name, "b".repeat(30));
        // Whitespace runs and control characters are one space; a cut leaves no trailing one.
        let route = Route::new(vec![
            wp("  Brücke\n\t Süd \u{7} Tor ", 0.0, 0.0),
            wp(&format!("{} tail", "c".repeat(31)), 0.0, 0.0),
        ])
        .unwrap();
        assert_eq!(route.waypoints()[0].name, "Brücke Süd Tor");
        assert_eq!(route.waypoints()[1].name, "c".repeat(31));
        // Normalised names stay as they are.
        let again = Route::new(route.waypoints().to_vec()).unwrap();
        assert_eq!(again, route);
        // Through the bus field and back, the name is the same.
        let mut field = [0u8; WAYPOINT_NAME_BYTES];
        let route = Route::from_gpx(BASECAMP_ROUTE).unwrap();
        for w in route.waypoints() {
            umbra_msg::set_fixed_str(&mut field, &w.name);
            assert_eq!(umbra_msg::fixed_str(&field), w.name.as_str());
        }
    }

    #[test]
    fn serde_round_trips_and_checks_what_it_reads() {
        let route = Route::from_gpx(BASECAMP_ROUTE).unwrap();
        let json = serde_json::to_string(&route).unwrap();
        assert!(
            json.starts_with("{\"waypoints\":[{\"name\":\"Hof & Scheune\""),
            "{json}"
        );
        assert_eq!(serde_json::from_str::<Route>(&json).unwrap(), route);
        assert!(serde_json::from_str::<Route>("{\"waypoints\":[]}").is_err());
        let bad =
            "{\"waypoints\":[{\"name\":\"x\",\"lat_deg\":91.0,\"lon_deg\":0.0,\"radius_m\":null}]}";
        let e = serde_json::from_str::<Route>(bad).unwrap_err();
        assert!(
            e.to_string()
                .contains("waypoint 1: latitude 91 is outside -90..90"),
            "{e}"
        );
    }
}
