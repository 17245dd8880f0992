//! The YAML that Duckietown's calibration tools write, and no more: block mappings, block
//! sequences of scalars (`- 1.0`, PyYAML's default), flow sequences of scalars (`[1, 2,` possibly
//! continued on the next lines, as PyYAML wraps long ones), plain and quoted scalars, and `#`
//! comments. Every node keeps its line, so that a wrong value is reported where it is. Anything
//! outside that subset (anchors, multi-line strings, nested flow collections) is refused with
//! its line rather than misread. Start-up only.

use std::fmt;

/// A parsed node and the 1-based line it starts on.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    pub line: usize,
    pub value: Value,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// A scalar's text, quotes removed; an empty value (`key:` with nothing under it) is "".
    Scalar(String),
    Sequence(Vec<Node>),
    Mapping(Vec<(String, Node)>),
}

/// A syntax error and its 1-based line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SyntaxError {
    pub line: usize,
    pub message: String,
}

impl fmt::Display for SyntaxError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}: {}", self.line, self.message)
    }
}

struct Line<'a> {
    number: usize,
    indent: usize,
    text: &'a str,
}

/// Parse a document whose top level is a mapping.
pub fn parse(text: &str) -> Result<Node, SyntaxError> {
    let mut lines = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let number = i + 1;
        if raw[..raw.len() - raw.trim_start().len()].contains('\t') {
            return Err(error(
                number,
                "a tab in the indentation (YAML indents with spaces)",
            ));
        }
        let content = strip_comment(raw).trim_end();
        if content.trim().is_empty() || content.trim() == "---" {
            continue;
        }
        let indent = content.len() - content.trim_start().len();
        lines.push(Line {
            number,
            indent,
            text: content.trim_start(),
        });
    }
    let Some(first) = lines.first() else {
        return Err(error(1, "the file is empty: expected a mapping of keys"));
    };
    let (indent, line) = (first.indent, first.number);
    let mut at = 0;
    let root = mapping(&lines, &mut at, indent)?;
    if let Some(extra) = lines.get(at) {
        return Err(error(
            extra.number,
            "this line is indented less than the first key but is not a key of the document",
        ));
    }
    Ok(Node { line, value: root })
}

fn error(line: usize, message: impl Into<String>) -> SyntaxError {
    SyntaxError {
        line,
        message: message.into(),
    }
}

/// The line without a comment: `#` at its start or after a space, outside quotes.
fn strip_comment(line: &str) -> &str {
    let mut quote = None;
    let mut previous = ' ';
    for (i, c) in line.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '\'' || c == '"' => quote = Some(c),
            None if c == '#' && previous.is_whitespace() => return &line[..i],
            None => {}
        }
        previous = c;
    }
    line
}

fn mapping(lines: &[Line], at: &mut usize, indent: usize) -> Result<Value, SyntaxError> {
    let mut entries: Vec<(String, Node)> = Vec::new();
    while let Some(line) = lines.get(*at) {
        if line.indent < indent {
            break;
        }
        if line.indent > indent {
            return Err(error(line.number, "unexpected indentation"));
        }
        if line.text.starts_with("- ") || line.text == "-" {
            return Err(error(
                line.number,
                "a sequence item where a key was expected",
            ));
        }
        let (key, rest) = split_key(line)?;
        if entries.iter().any(|(k, _)| k == key) {
            return Err(error(line.number, format!("key {key:?} appears twice")));
        }
        *at += 1;
        let node = if rest.is_empty() {
            match lines.get(*at) {
                Some(next) if next.indent >= indent && is_item(next) => Node {
                    line: next.number,
                    value: block_sequence(lines, at, next.indent)?,
                },
                Some(next) if next.indent > indent => Node {
                    line: next.number,
                    value: mapping(lines, at, next.indent)?,
                },
                _ => Node {
                    line: line.number,
                    value: Value::Scalar(String::new()),
                },
            }
        } else if rest.starts_with('[') {
            flow_sequence(lines, at, line.number, rest, indent)?
        } else {
            Node {
                line: line.number,
                value: Value::Scalar(scalar(rest, line.number)?),
            }
        };
        entries.push((key.to_owned(), node));
    }
    Ok(Value::Mapping(entries))
}

fn is_item(line: &Line) -> bool {
    line.text.starts_with("- ") || line.text == "-"
}

fn split_key<'a>(line: &Line<'a>) -> Result<(&'a str, &'a str), SyntaxError> {
    let text = line.text;
    let colon = text
        .find(": ")
        .or_else(|| text.ends_with(':').then(|| text.len() - 1))
        .ok_or_else(|| {
            error(
                line.number,
                format!("expected \"key: value\", found {text:?}"),
            )
        })?;
    let key = text[..colon].trim();
    let key = key
        .strip_prefix('"')
        .and_then(|k| k.strip_suffix('"'))
        .or_else(|| key.strip_prefix('\'').and_then(|k| k.strip_suffix('\'')))
        .unwrap_or(key);
    if key.is_empty() {
        return Err(error(line.number, "a key is empty"));
    }
    Ok((key, text[colon + 1..].trim()))
}

fn block_sequence(lines: &[Line], at: &mut usize, indent: usize) -> Result<Value, SyntaxError> {
    let mut items = Vec::new();
    while let Some(line) = lines.get(*at) {
        if line.indent != indent || !is_item(line) {
            if line.indent > indent {
                return Err(error(line.number, "unexpected indentation in a sequence"));
            }
            break;
        }
        let rest = line.text[1..].trim();
        if rest.is_empty()
            || rest.starts_with('[')
            || rest.starts_with('{')
            || split_key(line).is_ok()
        {
            return Err(error(
                line.number,
                "only sequences of plain values are supported here (no nested items)",
            ));
        }
        items.push(Node {
            line: line.number,
            value: Value::Scalar(scalar(rest, line.number)?),
        });
        *at += 1;
    }
    Ok(Value::Sequence(items))
}

/// `[a, b, ...]`, which may continue on the following lines (indented deeper than its key).
fn flow_sequence(
    lines: &[Line],
    at: &mut usize,
    first_line: usize,
    start: &str,
    key_indent: usize,
) -> Result<Node, SyntaxError> {
    let mut items = Vec::new();
    let mut text = start[1..].to_owned();
    let mut line_number = first_line;
    loop {
        if let Some(end) = text.find(']') {
            if !text[end + 1..].trim().is_empty() {
                return Err(error(line_number, "text after the closing ']'"));
            }
            text.truncate(end);
            push_items(&mut items, &text, line_number, true)?;
            break;
        }
        let complete = text.trim_end().ends_with(',');
        push_items(&mut items, &text, line_number, complete)?;
        match lines.get(*at) {
            Some(next) if next.indent > key_indent => {
                line_number = next.number;
                text = next.text.to_owned();
                *at += 1;
            }
            _ => {
                return Err(error(
                    first_line,
                    "a '[' sequence that is never closed with ']'",
                ));
            }
        }
    }
    Ok(Node {
        line: first_line,
        value: Value::Sequence(items),
    })
}

fn push_items(
    items: &mut Vec<Node>,
    text: &str,
    line: usize,
    complete: bool,
) -> Result<(), SyntaxError> {
    if text.contains('[') || text.contains('{') {
        return Err(error(
            line,
            "nested collections in a '[' sequence are not supported",
        ));
    }
    let mut parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.last() == Some(&"") {
        parts.pop();
    }
    if !complete && parts.is_empty() {
        return Ok(());
    }
    for p in parts {
        if p.is_empty() {
            return Err(error(line, "an empty item in a '[' sequence"));
        }
        items.push(Node {
            line,
            value: Value::Scalar(scalar(p, line)?),
        });
    }
    Ok(())
}

fn scalar(text: &str, line: usize) -> Result<String, SyntaxError> {
    for (q, name) in [('"', "double"), ('\'', "single")] {
        if let Some(inner) = text.strip_prefix(q) {
            return inner
                .strip_suffix(q)
                .map(str::to_owned)
                .ok_or_else(|| error(line, format!("a {name}-quoted value is not closed")));
        }
    }
    if text.starts_with(['&', '*', '!', '|', '>', '{']) {
        return Err(error(
            line,
            format!(
                "unsupported YAML in {text:?} (anchors, tags, block strings and '{{' mappings are not used by Duckietown's files)"
            ),
        ));
    }
    Ok(text.to_owned())
}

impl Node {
    /// The entry `key` of a mapping node.
    pub fn get(&self, key: &str) -> Option<&Node> {
        match &self.value {
            Value::Mapping(entries) => entries.iter().find(|(k, _)| k == key).map(|(_, n)| n),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scalars(n: &Node) -> Vec<&str> {
        match &n.value {
            Value::Sequence(items) => items
                .iter()
                .map(|i| match &i.value {
                    Value::Scalar(s) => s.as_str(),
                    other => panic!("{other:?}"),
                })
                .collect(),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn reads_flow_sequences_continued_on_later_lines_and_block_sequences() {
        let doc = parse(
            "camera_matrix:\n  cols: 3\n  data: [1.5, 0.0, 2,\n    3, 4]\n  rows: 3\n\
             homography:\n- 1.0e-05\n- -2   # a comment\nname: \"a # b\"\n",
        )
        .unwrap();
        let m = doc.get("camera_matrix").unwrap();
        assert_eq!(
            scalars(m.get("data").unwrap()),
            ["1.5", "0.0", "2", "3", "4"]
        );
        assert_eq!(m.get("rows").unwrap().line, 5);
        let h = doc.get("homography").unwrap();
        assert_eq!(scalars(h), ["1.0e-05", "-2"]);
        assert_eq!(h.line, 7);
        assert_eq!(
            doc.get("name").unwrap().value,
            Value::Scalar("a # b".into())
        );
    }

    #[test]
    fn refuses_what_it_does_not_read_with_the_line() {
        for (text, line, what) in [
            ("a: 1\n  b: 2\n", 2, "unexpected indentation"),
            ("a: [1, 2\n", 1, "never closed"),
            ("a: 1\na: 2\n", 2, "appears twice"),
            ("a:\n- [1]\n", 2, "plain values"),
            ("a: &x 1\n", 1, "unsupported"),
            ("just text\n", 1, "expected \"key: value\""),
            ("a: [1, , 2]\n", 1, "empty item"),
            ("", 1, "empty"),
        ] {
            let e = parse(text).unwrap_err();
            assert_eq!(e.line, line, "{text:?}: {e}");
            assert!(e.message.contains(what), "{text:?}: {e}");
        }
    }
}
