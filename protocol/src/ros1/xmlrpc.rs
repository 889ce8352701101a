//! XML-RPC as the ROS 1 master and slave APIs use it: values, `methodCall`,
//! `methodResponse` (and faults), and ROS's `[code, statusMessage, value]` convention.
//! Parsing uses `roxmltree` (no DTD, no external entities) with a nesting limit.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::Ros1Error;

/// Deepest value nesting accepted (the ROS APIs use three levels).
pub const MAX_DEPTH: usize = 32;

/// An XML-RPC value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `<int>` / `<i4>` (and `<i8>` when it fits).
    Int(i32),
    /// `<boolean>`.
    Bool(bool),
    /// `<string>` or an untyped value.
    String(String),
    /// `<double>`.
    Double(f64),
    /// `<array>`.
    Array(Vec<Value>),
    /// `<struct>`.
    Struct(BTreeMap<String, Value>),
    /// `<base64>` (kept as its text), `<dateTime.iso8601>` and other scalars as their text.
    Other(String),
}

impl Value {
    /// The string, if this is one.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Self::String(s) => Some(s),
            _ => None,
        }
    }
    /// The integer, if this is one.
    pub fn as_int(&self) -> Option<i32> {
        match self {
            Self::Int(i) => Some(*i),
            _ => None,
        }
    }
    /// The elements, if this is an array.
    pub fn as_array(&self) -> Option<&[Value]> {
        match self {
            Self::Array(a) => Some(a),
            _ => None,
        }
    }
    /// An array of strings (e.g. a ROS parameter list of joint names).
    pub fn as_strings(&self) -> Option<Vec<String>> {
        self.as_array()?
            .iter()
            .map(|v| v.as_str().map(str::to_owned))
            .collect()
    }

    fn write(&self, out: &mut String) {
        out.push_str("<value>");
        match self {
            Self::Int(i) => {
                let _ = write!(out, "<int>{i}</int>");
            }
            Self::Bool(b) => {
                let _ = write!(out, "<boolean>{}</boolean>", u8::from(*b));
            }
            Self::String(s) | Self::Other(s) => {
                out.push_str("<string>");
                escape(s, out);
                out.push_str("</string>");
            }
            Self::Double(d) => {
                let _ = write!(out, "<double>{d:?}</double>");
            }
            Self::Array(a) => {
                out.push_str("<array><data>");
                for v in a {
                    v.write(out);
                }
                out.push_str("</data></array>");
            }
            Self::Struct(m) => {
                out.push_str("<struct>");
                for (k, v) in m {
                    out.push_str("<member><name>");
                    escape(k, out);
                    out.push_str("</name>");
                    v.write(out);
                    out.push_str("</member>");
                }
                out.push_str("</struct>");
            }
        }
        out.push_str("</value>");
    }
}

impl From<&str> for Value {
    fn from(s: &str) -> Self {
        Self::String(s.to_owned())
    }
}
impl From<String> for Value {
    fn from(s: String) -> Self {
        Self::String(s)
    }
}
impl From<i32> for Value {
    fn from(i: i32) -> Self {
        Self::Int(i)
    }
}

fn escape(s: &str, out: &mut String) {
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            c => out.push(c),
        }
    }
}

/// A `methodCall` document.
pub fn encode_call(method: &str, params: &[Value]) -> String {
    let mut out = String::from("<?xml version=\"1.0\"?><methodCall><methodName>");
    escape(method, &mut out);
    out.push_str("</methodName><params>");
    for p in params {
        out.push_str("<param>");
        p.write(&mut out);
        out.push_str("</param>");
    }
    out.push_str("</params></methodCall>");
    out
}

/// A successful `methodResponse` document.
pub fn encode_response(value: &Value) -> String {
    let mut out = String::from("<?xml version=\"1.0\"?><methodResponse><params><param>");
    value.write(&mut out);
    out.push_str("</param></params></methodResponse>");
    out
}

/// A fault `methodResponse` document.
pub fn encode_fault(code: i32, message: &str) -> String {
    let mut m = BTreeMap::new();
    m.insert("faultCode".to_owned(), Value::Int(code));
    m.insert("faultString".to_owned(), Value::from(message));
    let mut out = String::from("<?xml version=\"1.0\"?><methodResponse><fault>");
    Value::Struct(m).write(&mut out);
    out.push_str("</fault></methodResponse>");
    out
}

/// ROS's reply triple `[code, statusMessage, value]`.
pub fn ros_reply(code: i32, status: &str, value: Value) -> Value {
    Value::Array(vec![Value::Int(code), Value::from(status), value])
}

/// A decoded `methodResponse`.
#[derive(Debug, Clone, PartialEq)]
pub enum Response {
    /// The single return value.
    Ok(Value),
    /// A fault.
    Fault {
        /// `faultCode`.
        code: i32,
        /// `faultString`.
        message: String,
    },
}

fn xml_err(e: impl std::fmt::Display) -> Ros1Error {
    Ros1Error::Xml(e.to_string())
}

fn elements<'a, 'i>(
    n: roxmltree::Node<'a, 'i>,
) -> impl Iterator<Item = roxmltree::Node<'a, 'i>> + 'a {
    n.children().filter(roxmltree::Node::is_element)
}

fn child<'a, 'i>(
    n: roxmltree::Node<'a, 'i>,
    name: &'static str,
) -> Result<roxmltree::Node<'a, 'i>, Ros1Error> {
    elements(n)
        .find(|c| c.has_tag_name(name))
        .ok_or_else(|| Ros1Error::Xml(format!("<{}> lacks <{name}>", n.tag_name().name())))
}

fn text(n: roxmltree::Node<'_, '_>) -> String {
    n.children()
        .filter(roxmltree::Node::is_text)
        .filter_map(|t| t.text())
        .collect()
}

fn parse_value(n: roxmltree::Node<'_, '_>, depth: usize) -> Result<Value, Ros1Error> {
    if depth > MAX_DEPTH {
        return Err(Ros1Error::Xml(format!(
            "values nested deeper than {MAX_DEPTH}"
        )));
    }
    let Some(t) = elements(n).next() else {
        return Ok(Value::String(text(n)));
    };
    let s = text(t);
    Ok(match t.tag_name().name() {
        "int" | "i4" | "i8" => Value::Int(
            s.trim()
                .parse::<i64>()
                .ok()
                .and_then(|i| i32::try_from(i).ok())
                .ok_or_else(|| Ros1Error::Xml(format!("bad int {s:?}")))?,
        ),
        "boolean" => Value::Bool(match s.trim() {
            "1" | "true" => true,
            "0" | "false" => false,
            o => return Err(Ros1Error::Xml(format!("bad boolean {o:?}"))),
        }),
        "string" => Value::String(s),
        "double" => Value::Double(
            s.trim()
                .parse()
                .map_err(|_| Ros1Error::Xml(format!("bad double {s:?}")))?,
        ),
        "array" => {
            let data = child(t, "data")?;
            Value::Array(
                elements(data)
                    .filter(|v| v.has_tag_name("value"))
                    .map(|v| parse_value(v, depth + 1))
                    .collect::<Result<_, _>>()?,
            )
        }
        "struct" => {
            let mut m = BTreeMap::new();
            for member in elements(t).filter(|c| c.has_tag_name("member")) {
                let name = text(child(member, "name")?);
                let v = parse_value(child(member, "value")?, depth + 1)?;
                m.insert(name, v);
            }
            Value::Struct(m)
        }
        _ => Value::Other(s),
    })
}

fn parse_doc(xml: &str) -> Result<roxmltree::Document<'_>, Ros1Error> {
    roxmltree::Document::parse_with_options(
        xml,
        roxmltree::ParsingOptions {
            allow_dtd: false,
            nodes_limit: 100_000,
            ..roxmltree::ParsingOptions::default()
        },
    )
    .map_err(xml_err)
}

fn params(n: roxmltree::Node<'_, '_>) -> Result<Vec<Value>, Ros1Error> {
    let Some(ps) = elements(n).find(|c| c.has_tag_name("params")) else {
        return Ok(Vec::new());
    };
    elements(ps)
        .filter(|p| p.has_tag_name("param"))
        .map(|p| parse_value(child(p, "value")?, 0))
        .collect()
}

/// Decodes a `methodCall`: the method name and its parameters.
pub fn decode_call(xml: &str) -> Result<(String, Vec<Value>), Ros1Error> {
    let doc = parse_doc(xml)?;
    let root = doc.root_element();
    if !root.has_tag_name("methodCall") {
        return Err(Ros1Error::Xml(format!(
            "expected <methodCall>, got <{}>",
            root.tag_name().name()
        )));
    }
    let name = text(child(root, "methodName")?).trim().to_owned();
    Ok((name, params(root)?))
}

/// Decodes a `methodResponse`.
pub fn decode_response(xml: &str) -> Result<Response, Ros1Error> {
    let doc = parse_doc(xml)?;
    let root = doc.root_element();
    if !root.has_tag_name("methodResponse") {
        return Err(Ros1Error::Xml(format!(
            "expected <methodResponse>, got <{}>",
            root.tag_name().name()
        )));
    }
    if let Some(f) = elements(root).find(|c| c.has_tag_name("fault")) {
        let v = parse_value(child(f, "value")?, 0)?;
        let Value::Struct(m) = v else {
            return Err(Ros1Error::Xml("fault is not a struct".into()));
        };
        return Ok(Response::Fault {
            code: m.get("faultCode").and_then(Value::as_int).unwrap_or(0),
            message: m
                .get("faultString")
                .and_then(Value::as_str)
                .unwrap_or_default()
                .to_owned(),
        });
    }
    let mut ps = params(root)?;
    if ps.len() != 1 {
        return Err(Ros1Error::Xml(format!(
            "a response has one value, got {}",
            ps.len()
        )));
    }
    Ok(Response::Ok(ps.remove(0)))
}

/// The value of a ROS API reply `[code, statusMessage, value]`; code 1 is success.
pub fn ros_value(response: Response) -> Result<Value, Ros1Error> {
    match response {
        Response::Fault { code, message } => {
            Err(Ros1Error::Xml(format!("fault {code}: {message}")))
        }
        Response::Ok(Value::Array(mut a)) if a.len() == 3 => {
            let v = a.pop().unwrap_or(Value::Int(0));
            let status = a.pop().unwrap_or(Value::Int(0));
            let code = a.pop().unwrap_or(Value::Int(0));
            match code {
                Value::Int(1) => Ok(v),
                Value::Int(c) => Err(Ros1Error::Xml(format!(
                    "ROS API code {c}: {}",
                    status.as_str().unwrap_or("")
                ))),
                o => Err(Ros1Error::Xml(format!("ROS API code is not an int: {o:?}"))),
            }
        }
        Response::Ok(o) => Err(Ros1Error::Xml(format!(
            "ROS API reply is not [code, status, value]: {o:?}"
        ))),
    }
}
