//! Source positions of YAML values, by path.
//!
//! serde gives positions only for syntax and type errors; the checks that come after (a
//! duplicate sysid, a base outside the geofence) need the line of the value they refuse.
//! [`Locations::of`] walks the document's parse events once and records where every node
//! starts, keyed by a path such as `agents[1].sysid`.

use std::collections::HashMap;
use yaml_rust2::parser::{Event, MarkedEventReceiver, Parser};
use yaml_rust2::scanner::Marker;

/// Line and column, both 1-based.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pos {
    pub line: usize,
    pub column: usize,
}

#[derive(Debug, Default)]
pub struct Locations {
    nodes: HashMap<String, Pos>,
}

enum Frame {
    Map { path: String, key: Option<String> },
    Seq { path: String, index: usize },
}

#[derive(Default)]
struct Walker {
    stack: Vec<Frame>,
    nodes: HashMap<String, Pos>,
}

impl Walker {
    /// The path of the node that starts now, or `None` if it is a mapping key.
    fn node_path(&mut self, ev: &Event) -> Option<String> {
        match self.stack.last_mut() {
            None => Some(String::new()),
            Some(Frame::Seq { path, index }) => {
                let p = format!("{path}[{index}]");
                *index += 1;
                Some(p)
            }
            Some(Frame::Map { path, key }) => match key.take() {
                Some(k) => Some(if path.is_empty() { k } else { format!("{path}.{k}") }),
                None => {
                    // A key: remember it (complex keys are recorded by their text, or "?").
                    *key = Some(match ev {
                        Event::Scalar(s, ..) => s.clone(),
                        _ => "?".into(),
                    });
                    None
                }
            },
        }
    }
}

impl MarkedEventReceiver for Walker {
    fn on_event(&mut self, ev: Event, mark: Marker) {
        let pos = Pos { line: mark.line(), column: mark.col() + 1 };
        match &ev {
            Event::Scalar(..) | Event::Alias(..) => {
                if let Some(p) = self.node_path(&ev) {
                    self.nodes.entry(p).or_insert(pos);
                }
            }
            Event::MappingStart(..) | Event::SequenceStart(..) => {
                let path = self.node_path(&ev).unwrap_or_else(|| "?".into());
                self.nodes.entry(path.clone()).or_insert(pos);
                self.stack.push(if matches!(ev, Event::MappingStart(..)) {
                    Frame::Map { path, key: None }
                } else {
                    Frame::Seq { path, index: 0 }
                });
            }
            Event::MappingEnd | Event::SequenceEnd => {
                self.stack.pop();
            }
            _ => {}
        }
    }
}

impl Locations {
    /// Positions of every node of `source`; empty if the text does not parse (serde will
    /// have reported that error already, with its own position).
    pub fn of(source: &str) -> Locations {
        let mut w = Walker::default();
        let mut parser = Parser::new_from_str(source);
        if parser.load(&mut w, false).is_err() {
            return Locations::default();
        }
        Locations { nodes: w.nodes }
    }

    /// The position of the value at `path`, or of its nearest ancestor that exists.
    pub fn find(&self, path: &str) -> Pos {
        let mut p = path.to_string();
        loop {
            if let Some(pos) = self.nodes.get(&p) {
                return *pos;
            }
            match p.rfind(['.', '[']) {
                Some(i) => p.truncate(i),
                None => return self.nodes.get("").copied().unwrap_or(Pos { line: 1, column: 1 }),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_point_at_their_values() {
        let src = "a: 1\nlist:\n  - x: 2\n    y: [3, 4]\n  - x: 5\n";
        let l = Locations::of(src);
        assert_eq!(l.find("a"), Pos { line: 1, column: 4 });
        assert_eq!(l.find("list[0].x"), Pos { line: 3, column: 8 });
        assert_eq!(l.find("list[0].y[1]"), Pos { line: 4, column: 12 });
        assert_eq!(l.find("list[1].x"), Pos { line: 5, column: 8 });
        assert_eq!(l.find("list[1].nope"), l.find("list[1]"));
    }
}
