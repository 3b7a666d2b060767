//! Source positions of YAML values, by path, and the structural limits of a mission file.
//!
//! serde gives positions only for syntax and type errors; the checks that come after (a
//! duplicate sysid, a base outside the geofence) need the line of the value they refuse.
//! [`Locations::scan`] walks the document's parse events once and records where every node
//! starts, keyed by a path such as `agents[1].sysid`.
//!
//! The walk is also the mission loader's guard against hostile structure. It runs libyaml,
//! the very parser serde_yaml uses afterwards, one event at a time, and stops at the first
//! node nested deeper than [`MAX_NESTING_DEPTH`]: libyaml's time grows faster than linearly
//! with the nesting depth (100 000 levels of `[` took 50 s to refuse), so a file must be
//! refused before the whole of it is parsed. Each event costs libyaml work proportional to
//! the depth at most, so the scan is linear in the file's size with the depth capped. A
//! file that passes has the same event stream for serde, so serde never sees a deep file.

use std::collections::HashMap;
use std::mem::MaybeUninit;
use std::ptr::NonNull;

/// Deepest nesting of mappings and sequences a mission may have. The schema itself needs
/// five (`targets.motion.t1[0]` written as `{x: .., y: ..}`); the margin is for hand-written
/// files, and anything deeper is refused before it is parsed in full.
pub const MAX_NESTING_DEPTH: usize = 32;

/// Paths longer than this (in bytes) are not recorded: an error under such a node points at
/// its nearest recorded ancestor. Real mission paths are under 40 bytes; the bound keeps a
/// file of long keys nested deep from costing memory quadratic in its size.
const MAX_PATH_BYTES: usize = 256;

/// Line and column, both 1-based.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pos {
    pub line: usize,
    pub column: usize,
}

/// A file the scan refused: a YAML syntax error, or nesting beyond [`MAX_NESTING_DEPTH`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScanError {
    pub pos: Pos,
    /// For a refusal of depth, the YAML path of the field the deep value is in
    /// (`targets.seed`); empty for syntax errors.
    pub path: String,
    pub message: String,
}

#[derive(Debug, Default)]
pub struct Locations {
    nodes: HashMap<String, Pos>,
}

/// A path being built, or `None` once it got too long to be worth recording.
type Path = Option<String>;

enum Frame {
    Map { path: Path, key: Option<Path> },
    Seq { path: Path, index: usize },
}

#[derive(Default)]
struct Walker {
    stack: Vec<Frame>,
    nodes: HashMap<String, Pos>,
}

fn join(parent: &Path, child: std::fmt::Arguments<'_>, dot: bool) -> Path {
    let parent = parent.as_ref()?;
    let p = if parent.is_empty() || !dot { format!("{parent}{child}") } else { format!("{parent}.{child}") };
    (p.len() <= MAX_PATH_BYTES).then_some(p)
}

impl Walker {
    /// The path of the node that starts now, or `None` if it is a mapping key. A scalar key
    /// is remembered for the value that follows (complex keys are recorded as "?").
    fn node_path(&mut self, key_text: Option<&[u8]>) -> Option<Path> {
        match self.stack.last_mut() {
            None => Some(Some(String::new())),
            Some(Frame::Seq { path, index }) => {
                let p = join(path, format_args!("[{index}]"), false);
                *index += 1;
                Some(p)
            }
            Some(Frame::Map { path, key }) => match key.take() {
                Some(k) => Some(k),
                None => {
                    *key = Some(match key_text {
                        Some(t) if t.len() > MAX_PATH_BYTES => None,
                        Some(t) => join(path, format_args!("{}", String::from_utf8_lossy(t)), true),
                        None => join(path, format_args!("?"), true),
                    });
                    None
                }
            },
        }
    }

    /// The path of the innermost recorded mapping value, without the list indices under it.
    fn field(&self) -> String {
        let inner = self.stack.iter().rev().find_map(|f| match f {
            Frame::Map { path, .. } | Frame::Seq { path, .. } => path.clone(),
        });
        let mut p = inner.unwrap_or_default();
        while p.ends_with(']') {
            match p.rfind('[') {
                Some(i) => p.truncate(i),
                None => break,
            }
        }
        p
    }

    fn record(&mut self, path: Path, pos: Pos) {
        if let Some(p) = path {
            self.nodes.entry(p).or_insert(pos);
        }
    }
}

/// libyaml's parser over one string, freed on drop. Boxed: libyaml keeps a pointer to the
/// parser itself (its read handler's data), so it must not move once the input is set.
struct LibYaml<'a> {
    sys: Box<MaybeUninit<unsafe_libyaml::yaml_parser_t>>,
    _input: std::marker::PhantomData<&'a [u8]>,
}

enum Event<'e> {
    /// Mapping or sequence start.
    Open { mapping: bool },
    /// Mapping or sequence end.
    Close,
    /// A scalar (its text) or an alias (`None`).
    Leaf(Option<&'e [u8]>),
    StreamEnd,
    Other,
}

impl<'a> LibYaml<'a> {
    fn new(input: &'a [u8]) -> Option<LibYaml<'a>> {
        let mut sys = Box::new(MaybeUninit::<unsafe_libyaml::yaml_parser_t>::uninit());
        // SAFETY: `yaml_parser_initialize` initializes the boxed (never moved) parser; it
        // fails only when out of memory, and then there is nothing to free. The input
        // outlives the parser (lifetime 'a).
        unsafe {
            let p = sys.as_mut_ptr();
            if unsafe_libyaml::yaml_parser_initialize(p).fail {
                return None;
            }
            unsafe_libyaml::yaml_parser_set_encoding(p, unsafe_libyaml::YAML_UTF8_ENCODING);
            unsafe_libyaml::yaml_parser_set_input_string(p, input.as_ptr(), input.len() as u64);
        }
        Some(LibYaml { sys, _input: std::marker::PhantomData })
    }

    /// The next event, handed to `f` with its start position (the event is freed after).
    fn next<T>(&mut self, f: impl FnOnce(Event<'_>, Pos) -> T) -> Result<T, ScanError> {
        let mut event = MaybeUninit::<unsafe_libyaml::yaml_event_t>::uninit();
        // SAFETY: the parser is initialized (see `new`); a successful `yaml_parser_parse`
        // initializes `event`, whose scalar data is read before `yaml_event_delete` frees it.
        unsafe {
            let p = self.sys.as_mut_ptr();
            if (&*p).error != unsafe_libyaml::YAML_NO_ERROR || unsafe_libyaml::yaml_parser_parse(p, event.as_mut_ptr()).fail {
                return Err(parse_error(p));
            }
            let ev = event.as_mut_ptr();
            let m = (*ev).start_mark;
            let pos = Pos { line: m.line as usize + 1, column: m.column as usize + 1 };
            let kind = match (*ev).type_ {
                unsafe_libyaml::YAML_MAPPING_START_EVENT => Event::Open { mapping: true },
                unsafe_libyaml::YAML_SEQUENCE_START_EVENT => Event::Open { mapping: false },
                unsafe_libyaml::YAML_MAPPING_END_EVENT | unsafe_libyaml::YAML_SEQUENCE_END_EVENT => Event::Close,
                unsafe_libyaml::YAML_SCALAR_EVENT => {
                    let s = (*ev).data.scalar;
                    let text = if s.value.is_null() { &[][..] } else { std::slice::from_raw_parts(s.value, s.length as usize) };
                    Event::Leaf(Some(text))
                }
                unsafe_libyaml::YAML_ALIAS_EVENT => Event::Leaf(None),
                unsafe_libyaml::YAML_STREAM_END_EVENT => Event::StreamEnd,
                _ => Event::Other,
            };
            let out = f(kind, pos);
            unsafe_libyaml::yaml_event_delete(ev);
            Ok(out)
        }
    }
}

impl Drop for LibYaml<'_> {
    fn drop(&mut self) {
        // SAFETY: initialized in `new`, deleted once.
        unsafe { unsafe_libyaml::yaml_parser_delete(self.sys.as_mut_ptr()) }
    }
}

fn c_text(p: *const i8) -> Option<String> {
    let p = NonNull::new(p as *mut i8)?;
    // SAFETY: libyaml's problem and context strings are static NUL-terminated literals.
    Some(unsafe { std::ffi::CStr::from_ptr(p.as_ptr()) }.to_string_lossy().into_owned())
}

/// libyaml's error, worded as serde_yaml words it, positioned at the problem.
///
/// # Safety
/// `p` is an initialized parser whose last call failed.
unsafe fn parse_error(p: *const unsafe_libyaml::yaml_parser_t) -> ScanError {
    // SAFETY: see the function's contract; nothing else uses the parser meanwhile.
    let parser: &unsafe_libyaml::yaml_parser_t = unsafe { &*p };
    let (problem, pm, offset, context, cm) =
        (c_text(parser.problem), parser.problem_mark, parser.problem_offset, c_text(parser.context), parser.context_mark);
    let mut message = problem.unwrap_or_else(|| "the YAML parser failed".into());
    if let Some(context) = context {
        message.push_str(", ");
        message.push_str(&context);
        if (cm.line != 0 || cm.column != 0) && (cm.line != pm.line || cm.column != pm.column) {
            message.push_str(&format!(" at line {} column {}", cm.line + 1, cm.column + 1));
        }
    }
    let pos = if pm.line != 0 || pm.column != 0 || offset == 0 {
        Pos { line: pm.line as usize + 1, column: pm.column as usize + 1 }
    } else {
        // A reader error (bad encoding) has only a byte offset.
        Pos { line: 1, column: 1 }
    };
    ScanError { pos, path: String::new(), message }
}

impl Locations {
    /// Positions of every node of `source`; empty if the text does not scan (the loader
    /// reports that error itself, see [`Locations::scan`]).
    pub fn of(source: &str) -> Locations {
        Locations::scan(source).unwrap_or_default()
    }

    /// Parses `source` once, event by event: the positions of its nodes, or the first syntax
    /// error, or a refusal at the first node nested deeper than [`MAX_NESTING_DEPTH`]. Every
    /// document of a multi-document stream is scanned.
    pub fn scan(source: &str) -> Result<Locations, ScanError> {
        let Some(mut parser) = LibYaml::new(source.as_bytes()) else {
            return Err(ScanError {
                pos: Pos { line: 1, column: 1 },
                path: String::new(),
                message: "out of memory starting the YAML parser".into(),
            });
        };
        let mut w = Walker::default();
        loop {
            let step = parser.next(|ev, pos| -> Result<bool, ScanError> {
                match ev {
                    Event::Leaf(text) => {
                        if let Some(p) = w.node_path(text) {
                            w.record(p, pos);
                        }
                    }
                    Event::Open { mapping } => {
                        if w.stack.len() >= MAX_NESTING_DEPTH {
                            return Err(ScanError {
                                pos,
                                path: w.field(),
                                message: format!(
                                    "mappings and sequences nested more than {MAX_NESTING_DEPTH} levels deep; a mission needs at most 5"
                                ),
                            });
                        }
                        let path = w.node_path(None).unwrap_or(None);
                        w.record(path.clone(), pos);
                        w.stack.push(if mapping { Frame::Map { path, key: None } } else { Frame::Seq { path, index: 0 } });
                    }
                    Event::Close => {
                        w.stack.pop();
                    }
                    Event::StreamEnd => return Ok(true),
                    Event::Other => {}
                }
                Ok(false)
            })?;
            if step? {
                return Ok(Locations { nodes: w.nodes });
            }
        }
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

    #[test]
    fn nesting_at_the_limit_scans_and_one_deeper_is_refused_where_it_starts() {
        let ok = format!("{}{}", "[".repeat(MAX_NESTING_DEPTH), "]".repeat(MAX_NESTING_DEPTH));
        assert!(Locations::scan(&ok).is_ok());
        let deep = format!("a:\n  {}{}", "[".repeat(MAX_NESTING_DEPTH), "]".repeat(MAX_NESTING_DEPTH));
        let e = Locations::scan(&deep).unwrap_err();
        assert_eq!(e.pos, Pos { line: 2, column: 2 + MAX_NESTING_DEPTH });
        assert_eq!(e.path, "a");
        assert!(e.message.contains("nested more than 32 levels"), "{}", e.message);
    }

    #[test]
    fn syntax_errors_carry_their_position() {
        let e = Locations::scan("a: [1, 2\nb: 3\n").unwrap_err();
        assert_eq!(e.pos.line, 2);
        assert!(e.message.contains("while parsing a flow sequence at line 1 column 4"), "{}", e.message);
    }

    #[test]
    fn long_keys_are_not_recorded_but_their_ancestors_are() {
        let long = "k".repeat(MAX_PATH_BYTES + 1);
        let src = format!("a:\n  {long}:\n    b: 1\n");
        let l = Locations::of(&src);
        assert_eq!(l.find(&format!("a.{long}.b")), Pos { line: 2, column: 3 });
        assert_eq!(l.nodes.len(), 2, "{:?}", l.nodes.keys().map(|k| k.len()).collect::<Vec<_>>());
    }
}
