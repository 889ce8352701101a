//! The HTTP configuration pages `netftapi2.xml` and `netftcalapi.xml`: parser and writer.
//!
//! The parser is tolerant: element names match case-insensitively wherever they are in the
//! tree, text is trimmed, lists may be separated by `;` or `,`, counts may be written as
//! integer-valued decimals ("1000000.0"), and the unit aliases "Nm", "Nmm" and "kg-cm" are
//! accepted. It is strict where clients are strict: exactly one of each required element.

use super::units::{ForceUnit, TorqueUnit};
use super::{NetftError, clip};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// Largest XML document accepted, in bytes.
pub const MAX_XML_LEN: usize = 64 * 1024;
/// Largest number of XML nodes accepted.
const MAX_NODES: u32 = 4096;

/// The fields of `/netftapi2.xml` the bridge uses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetFtSettings {
    /// `prodname`: product name (required).
    pub product_name: String,
    /// `setcfgsel`: index of the active configuration.
    pub active_config: Option<u32>,
    /// `cfgnam`: configuration name.
    pub config_name: Option<String>,
    /// `cfgcalsel`: calibration index used by this configuration.
    pub calibration_index: Option<u32>,
    /// `cfgcpf`: counts per force unit (required).
    pub counts_per_force: u32,
    /// `cfgcpt`: counts per torque unit (required).
    pub counts_per_torque: u32,
    /// `scfgfu`: force unit (required).
    pub force_unit: ForceUnit,
    /// `scfgtu`: torque unit (required).
    pub torque_unit: TorqueUnit,
    /// `cfgmr`: max ratings, six values separated by `;`.
    pub max_ratings: Option<[f64; 6]>,
    /// `comrdtrate`: RDT output rate in Hz.
    pub rdt_rate_hz: Option<u32>,
    /// `setbias`: six gauge biases separated by `;`.
    pub gauge_bias: Option<[i32; 6]>,
}

/// The fields of `/netftcalapi.xml` (root `netftCalibration`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetFtCalibrationXml {
    /// `calsn`: calibration serial number.
    pub serial: String,
    /// `calcpf`: counts per force unit.
    pub counts_per_force: u32,
    /// `calcpt`: counts per torque unit.
    pub counts_per_torque: u32,
}

fn parse_doc(text: &str) -> Result<roxmltree::Document<'_>, NetftError> {
    if text.len() > MAX_XML_LEN {
        return Err(NetftError::Oversized {
            max: MAX_XML_LEN,
            actual: text.len(),
        });
    }
    let opts = roxmltree::ParsingOptions {
        allow_dtd: false,
        nodes_limit: MAX_NODES,
        ..Default::default()
    };
    roxmltree::Document::parse_with_options(text, opts).map_err(|e| NetftError::Xml(e.to_string()))
}

/// Converts raw bytes to text for the parsers, with the size limit checked first.
pub fn bytes_to_text(bytes: &[u8]) -> Result<&str, NetftError> {
    if bytes.len() > MAX_XML_LEN {
        return Err(NetftError::Oversized {
            max: MAX_XML_LEN,
            actual: bytes.len(),
        });
    }
    std::str::from_utf8(bytes).map_err(|e| NetftError::Xml(e.to_string()))
}

/// The trimmed text of the single element named `name` (case-insensitive), if present.
fn find_one<'a>(
    doc: &'a roxmltree::Document<'_>,
    name: &'static str,
) -> Result<Option<&'a str>, NetftError> {
    let mut found = None;
    for node in doc.descendants().filter(|n| n.is_element()) {
        if node.tag_name().name().eq_ignore_ascii_case(name) {
            if found.is_some() {
                return Err(NetftError::DuplicateElement(name));
            }
            found = Some(node.text().unwrap_or("").trim());
        }
    }
    Ok(found)
}

fn require<'a>(
    doc: &'a roxmltree::Document<'_>,
    name: &'static str,
) -> Result<&'a str, NetftError> {
    find_one(doc, name)?.ok_or(NetftError::MissingElement(name))
}

fn bad(element: &'static str, value: &str) -> NetftError {
    NetftError::BadElementValue {
        element,
        value: clip(value),
    }
}

/// Parses a count: a u32, or an integer-valued decimal in u32 range.
fn parse_count(element: &'static str, text: &str) -> Result<u32, NetftError> {
    if let Ok(v) = text.parse::<u32>() {
        return Ok(v);
    }
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&v) => {
            Ok(v as u32)
        }
        _ => Err(bad(element, text)),
    }
}

fn split_list(text: &str) -> impl Iterator<Item = &str> {
    text.split([';', ','])
        .map(str::trim)
        .filter(|s| !s.is_empty())
}

fn parse_six<T: Copy + Default + std::str::FromStr>(
    element: &'static str,
    text: &str,
    check: impl Fn(&T) -> bool,
) -> Result<[T; 6], NetftError> {
    let mut out = [T::default(); 6];
    let mut n = 0;
    for item in split_list(text) {
        let value: T = item.parse().map_err(|_| bad(element, text))?;
        if !check(&value) {
            return Err(bad(element, text));
        }
        *out.get_mut(n).ok_or_else(|| bad(element, text))? = value;
        n += 1;
    }
    if n == 6 {
        Ok(out)
    } else {
        Err(bad(element, text))
    }
}

fn optional<T>(
    doc: &roxmltree::Document<'_>,
    name: &'static str,
    parse: impl Fn(&str) -> Result<T, NetftError>,
) -> Result<Option<T>, NetftError> {
    find_one(doc, name)?.map(parse).transpose()
}

impl NetFtSettings {
    /// Parses `netftapi2.xml` from raw bytes (size-limited, UTF-8).
    pub fn parse_bytes(bytes: &[u8]) -> Result<Self, NetftError> {
        Self::parse(bytes_to_text(bytes)?)
    }

    /// Parses `netftapi2.xml`.
    pub fn parse(text: &str) -> Result<Self, NetftError> {
        let doc = parse_doc(text)?;
        let force = require(&doc, "scfgfu")?;
        let torque = require(&doc, "scfgtu")?;
        Ok(Self {
            product_name: require(&doc, "prodname")?.to_owned(),
            active_config: optional(&doc, "setcfgsel", |t| parse_count("setcfgsel", t))?,
            config_name: find_one(&doc, "cfgnam")?.map(str::to_owned),
            calibration_index: optional(&doc, "cfgcalsel", |t| parse_count("cfgcalsel", t))?,
            counts_per_force: parse_count("cfgcpf", require(&doc, "cfgcpf")?)?,
            counts_per_torque: parse_count("cfgcpt", require(&doc, "cfgcpt")?)?,
            force_unit: ForceUnit::from_name(force)?,
            torque_unit: TorqueUnit::from_name(torque)?,
            max_ratings: optional(&doc, "cfgmr", |t| {
                parse_six::<f64>("cfgmr", t, |v| v.is_finite())
            })?,
            rdt_rate_hz: optional(&doc, "comrdtrate", |t| parse_count("comrdtrate", t))?,
            gauge_bias: optional(&doc, "setbias", |t| {
                parse_six::<i32>("setbias", t, |_| true)
            })?,
        })
    }

    /// Writes the document the device serves (root `netft`), readable by [`Self::parse`].
    /// Fails on text that XML cannot carry or that would not read back (control characters,
    /// surrounding whitespace), on non-finite max ratings, and on output over [`MAX_XML_LEN`].
    pub fn to_xml(&self) -> Result<String, NetftError> {
        let mut out = String::with_capacity(512);
        out.push_str("<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<netft>\n");
        element(&mut out, "prodname", &self.product_name)?;
        if let Some(v) = self.active_config {
            element(&mut out, "setcfgsel", &v.to_string())?;
        }
        if let Some(v) = &self.config_name {
            element(&mut out, "cfgnam", v)?;
        }
        if let Some(v) = self.calibration_index {
            element(&mut out, "cfgcalsel", &v.to_string())?;
        }
        element(&mut out, "cfgcpf", &self.counts_per_force.to_string())?;
        element(&mut out, "cfgcpt", &self.counts_per_torque.to_string())?;
        element(&mut out, "scfgfu", self.force_unit.name())?;
        element(&mut out, "scfgtu", self.torque_unit.name())?;
        if let Some(v) = &self.max_ratings {
            if v.iter().any(|x| !x.is_finite()) {
                return Err(bad("cfgmr", "non-finite"));
            }
            element(&mut out, "cfgmr", &join(v))?;
        }
        if let Some(v) = self.rdt_rate_hz {
            element(&mut out, "comrdtrate", &v.to_string())?;
        }
        if let Some(v) = &self.gauge_bias {
            element(&mut out, "setbias", &join(v))?;
        }
        out.push_str("</netft>\n");
        fits(out)
    }
}

impl NetFtCalibrationXml {
    /// Parses `netftcalapi.xml` from raw bytes (size-limited, UTF-8).
    pub fn parse_bytes(bytes: &[u8]) -> Result<Self, NetftError> {
        Self::parse(bytes_to_text(bytes)?)
    }

    /// Parses `netftcalapi.xml`.
    pub fn parse(text: &str) -> Result<Self, NetftError> {
        let doc = parse_doc(text)?;
        Ok(Self {
            serial: find_one(&doc, "calsn")?.unwrap_or("").to_owned(),
            counts_per_force: parse_count("calcpf", require(&doc, "calcpf")?)?,
            counts_per_torque: parse_count("calcpt", require(&doc, "calcpt")?)?,
        })
    }

    /// Writes the document the device serves (root `netftCalibration`).
    pub fn to_xml(&self) -> Result<String, NetftError> {
        let mut out = String::with_capacity(256);
        out.push_str("<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<netftCalibration>\n");
        element(&mut out, "calsn", &self.serial)?;
        element(&mut out, "calcpf", &self.counts_per_force.to_string())?;
        element(&mut out, "calcpt", &self.counts_per_torque.to_string())?;
        out.push_str("</netftCalibration>\n");
        fits(out)
    }
}

/// A written document must be readable by the parser, size limit included.
fn fits(out: String) -> Result<String, NetftError> {
    if out.len() > MAX_XML_LEN {
        Err(NetftError::Oversized {
            max: MAX_XML_LEN,
            actual: out.len(),
        })
    } else {
        Ok(out)
    }
}

fn join<T: std::fmt::Display>(values: &[T]) -> String {
    let mut s = String::new();
    for (i, v) in values.iter().enumerate() {
        if i > 0 {
            s.push(';');
        }
        let _ = write!(s, "{v}");
    }
    s
}

/// Appends `<name>escaped text</name>`.
fn element(out: &mut String, name: &'static str, text: &str) -> Result<(), NetftError> {
    if text.trim() != text || text.chars().any(char::is_control) {
        return Err(bad(name, text));
    }
    let _ = write!(out, "  <{name}>");
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            c => out.push(c),
        }
    }
    let _ = writeln!(out, "</{name}>");
    Ok(())
}
