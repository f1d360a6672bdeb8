//! A scan of a scenario's text before it is parsed as TOML: the per-agent
//! arrays taken out as flat numbers, and an estimate of what the TOML parse of
//! the rest needs.
//!
//! Parsing TOML into typed values builds the whole document first (the
//! `toml` crate: every token, every parser event, then a tree of values, then
//! the rows), about 60 bytes per token plus about 60 per value (see
//! [`PARSE_BYTES_PER_TOKEN`]): a 33 MB `reference` of 3·10⁶ short rows took
//! 2.0 GB. The scan streams the tokens once in constant memory (the same
//! lexer, `toml_parser`) and takes out the arrays that grow with the number of
//! agents — `[simulation]`'s `reference`, `initial_state`, `initial_heading`
//! and each `[[simulation.reference_change]]`'s `reference` — when they are
//! written in the plain form (a key of its table, an array of arrays of
//! numbers): their numbers are decoded as `toml` decodes them (the same bits),
//! and their text is blanked (spaces between the brackets; newlines kept, so every
//! offset, line and column of the rest stays where it was). Anything else
//! (strings, inline tables, dotted keys, a syntax error inside) takes nothing
//! out: then `toml` parses the text as it is and gives its own messages.

use std::borrow::Cow;
use toml_parser::lexer::{Token, TokenKind};
use toml_parser::{ParseError, Raw, Source, Span};

/// Measured upper envelope of the TOML parse's memory per token (`toml` 1.2:
/// the token, its parser event, their share of the tree). Fitted on the
/// peak RSS of `etfc check` on five kinds of content (docs/scenario.md,
/// "Size limits"): short floats in rows, long floats in rows, a dense matrix,
/// integer edge pairs, a flat list of integers.
pub(crate) const PARSE_BYTES_PER_TOKEN: f64 = 72.0;
/// Measured upper envelope of the TOML parse's memory per value (a number,
/// string, array or table: its tree node and its typed copy); see
/// [`PARSE_BYTES_PER_TOKEN`].
pub(crate) const PARSE_BYTES_PER_VALUE: f64 = 64.0;

/// Rows of numbers taken out of the text, flat: row `i` is
/// `data[ends[i - 1]..ends[i]]` (rows may differ in length; the scenario
/// checks their widths and names the row).
#[derive(Debug, Default)]
pub(crate) struct Rows {
    data: Vec<f64>,
    ends: Vec<usize>,
}

impl Rows {
    /// Number of rows.
    pub(crate) fn len(&self) -> usize {
        self.ends.len()
    }

    /// The rows as vectors (the scenario's representation).
    pub(crate) fn into_rows(self) -> Vec<Vec<f64>> {
        let mut start = 0;
        self.ends
            .iter()
            .map(|&e| {
                let r = self.data[start..e].to_vec();
                start = e;
                r
            })
            .collect()
    }
}

/// What [`scan`] found.
#[derive(Debug, Default)]
pub(crate) struct Prescan {
    /// The text with the taken arrays blanked, if any was taken.
    pub text: Option<String>,
    /// `[simulation].reference`.
    pub reference: Option<Rows>,
    /// `[simulation].initial_state`.
    pub initial_state: Option<Rows>,
    /// `[simulation].initial_heading`.
    pub initial_heading: Option<Vec<f64>>,
    /// The `reference` of each `[[simulation.reference_change]]`, in file order.
    pub changes: Vec<Option<Rows>>,
    /// Estimated peak bytes of the TOML parse of what is left.
    pub parse_bytes: f64,
}

/// The table a line belongs to.
#[derive(Clone, Copy, PartialEq)]
enum Table {
    Simulation,
    Change(usize),
    Other,
}

/// Where a taken array goes.
#[derive(Clone, Copy)]
enum Slot {
    Reference,
    InitialState,
    InitialHeading,
    Change(usize),
}

/// A stream of tokens with their count and the count of values started.
struct Tokens<'i> {
    src: Source<'i>,
    lexer: std::iter::Peekable<toml_parser::lexer::Lexer<'i>>,
    tokens: usize,
    values: usize,
    last: TokenKind,
    eof: Option<Token>,
}

impl<'i> Tokens<'i> {
    fn next(&mut self) -> Token {
        // The lexer ends with one `Eof` token; after it, that token again.
        let Some(t) = self.lexer.next().or(self.eof) else {
            unreachable!("the lexer ends with an Eof token")
        };
        if t.kind() == TokenKind::Eof {
            self.eof = Some(t);
            return t;
        }
        self.tokens += 1;
        let k = t.kind();
        let scalar = matches!(k, TokenKind::Atom | TokenKind::Dot);
        let starts_scalar = scalar && !matches!(self.last, TokenKind::Atom | TokenKind::Dot);
        if starts_scalar
            || matches!(
                k,
                TokenKind::LeftSquareBracket
                    | TokenKind::LeftCurlyBracket
                    | TokenKind::BasicString
                    | TokenKind::LiteralString
                    | TokenKind::MlBasicString
                    | TokenKind::MlLiteralString
            )
        {
            self.values += 1;
        }
        self.last = k;
        t
    }

    fn peek_kind(&mut self) -> TokenKind {
        self.lexer.peek().map_or(TokenKind::Eof, Token::kind)
    }

    fn text(&self, t: &Token) -> &'i str {
        &self.src.input()[t.span().start()..t.span().end()]
    }

    /// The next token that is not whitespace, a newline or a comment; `None`
    /// if a comment or newline is one `toml` refuses (a control character).
    fn next_solid(&mut self) -> Option<Token> {
        loop {
            let t = self.next();
            let mut err: Option<ParseError> = None;
            match t.kind() {
                TokenKind::Whitespace => continue,
                TokenKind::Comment => raw(self.src, &t).decode_comment(&mut err),
                TokenKind::Newline => raw(self.src, &t).decode_newline(&mut err),
                _ => return Some(t),
            }
            if err.is_some() {
                return None;
            }
        }
    }

    /// Skips the rest of a statement: up to a newline outside brackets.
    fn skip_statement(&mut self, mut depth: usize) {
        loop {
            match self.next().kind() {
                TokenKind::LeftSquareBracket | TokenKind::LeftCurlyBracket => depth += 1,
                TokenKind::RightSquareBracket | TokenKind::RightCurlyBracket => {
                    depth = depth.saturating_sub(1)
                }
                TokenKind::Newline if depth == 0 => return,
                TokenKind::Eof => return,
                _ => {}
            }
        }
    }
}

fn raw<'i>(src: Source<'i>, t: &Token) -> Raw<'i> {
    src.get(t.span())
        .expect("a token's span lies in its source")
}

/// Scans `text` (see the module documentation).
pub(crate) fn scan(text: &str) -> Prescan {
    let mut ts = Tokens {
        src: Source::new(text),
        lexer: Source::new(text).lex().peekable(),
        tokens: 0,
        values: 0,
        last: TokenKind::Eof,
        eof: None,
    };
    let mut out = Prescan::default();
    let mut taken: Vec<(usize, usize)> = Vec::new();
    let mut taken_tokens = (0usize, 0usize);
    let mut clean = true;
    let mut table = Table::Other;
    loop {
        let Some(t) = ts.next_solid() else {
            clean = false;
            ts.skip_statement(0);
            continue;
        };
        match t.kind() {
            TokenKind::Eof => break,
            TokenKind::LeftSquareBracket => {
                table = header(&mut ts, &mut out.changes);
            }
            TokenKind::Atom => {
                let slot = slot_of(table, ts.text(&t));
                let before = (ts.tokens, ts.values);
                match slot.and_then(|s| key_value(&mut ts).map(|open| (s, open))) {
                    Some((slot, open)) => {
                        let rows = !matches!(slot, Slot::InitialHeading);
                        match array(&mut ts, rows) {
                            Ok((numbers, close)) => {
                                taken.push((open, close));
                                taken_tokens.0 += ts.tokens - before.0;
                                taken_tokens.1 += ts.values - before.1;
                                store(&mut out, slot, numbers);
                            }
                            Err(depth) => {
                                clean = false;
                                ts.skip_statement(depth);
                            }
                        }
                    }
                    None => ts.skip_statement(0),
                }
            }
            TokenKind::RightSquareBracket | TokenKind::RightCurlyBracket => ts.skip_statement(0),
            TokenKind::LeftCurlyBracket => ts.skip_statement(1),
            _ => ts.skip_statement(0),
        }
    }
    if !clean || taken.is_empty() {
        // Nothing is taken out: `toml` reads the text as it is.
        let (tokens, values) = (ts.tokens, ts.values);
        out = Prescan::default();
        out.parse_bytes = estimate(tokens, values);
        return out;
    }
    out.parse_bytes = estimate(ts.tokens - taken_tokens.0, ts.values - taken_tokens.1);
    let mut bytes = text.as_bytes().to_vec();
    for (open, close) in taken {
        // `[`, then spaces and the newlines, then `]`: an empty array.
        for b in &mut bytes[open + 1..close] {
            if *b != b'\n' && *b != b'\r' {
                *b = b' ';
            }
        }
    }
    out.text = Some(String::from_utf8(bytes).expect("only whole ASCII tokens were blanked"));
    out
}

fn estimate(tokens: usize, values: usize) -> f64 {
    PARSE_BYTES_PER_TOKEN * tokens as f64 + PARSE_BYTES_PER_VALUE * values as f64
}

/// A table header (after its first `[`): the table it opens. Another spelling
/// of a change's header (a quoted key) is not counted: then the changes do
/// not match `toml`'s and the scenario parses the whole text with `toml`
/// (`scenario::parse_toml`).
fn header(ts: &mut Tokens<'_>, changes: &mut Vec<Option<Rows>>) -> Table {
    let mut words: Vec<&str> = Vec::new();
    loop {
        let t = ts.next();
        match t.kind() {
            TokenKind::Newline | TokenKind::Eof => break,
            TokenKind::Whitespace => {}
            TokenKind::Comment if words.last() == Some(&"]") => {}
            _ if words.len() < 8 => words.push(ts.text(&t)),
            _ => {
                ts.skip_statement(0);
                return Table::Other;
            }
        }
    }
    match words.as_slice() {
        ["simulation", "]"] => Table::Simulation,
        ["[", "simulation", ".", "reference_change", "]", "]"] => {
            changes.push(None);
            Table::Change(changes.len() - 1)
        }
        _ => Table::Other,
    }
}

fn slot_of(table: Table, key: &str) -> Option<Slot> {
    match (table, key) {
        (Table::Simulation, "reference") => Some(Slot::Reference),
        (Table::Simulation, "initial_state") => Some(Slot::InitialState),
        (Table::Simulation, "initial_heading") => Some(Slot::InitialHeading),
        (Table::Change(k), "reference") => Some(Slot::Change(k)),
        _ => None,
    }
}

/// After a plain key: `=` and the offset of the value's `[`, else `None`
/// (the rest of the statement is then the caller's to skip).
fn key_value(ts: &mut Tokens<'_>) -> Option<usize> {
    while ts.peek_kind() == TokenKind::Whitespace {
        ts.next();
    }
    if ts.peek_kind() != TokenKind::Equals {
        return None;
    }
    ts.next();
    while ts.peek_kind() == TokenKind::Whitespace {
        ts.next();
    }
    if ts.peek_kind() != TokenKind::LeftSquareBracket {
        return None;
    }
    Some(ts.next().span().start())
}

/// An array (after its `[`) of rows of numbers (`rows`) or of numbers: the
/// numbers and the offset of its `]`; on anything else the bracket depth
/// where it stopped.
fn array(ts: &mut Tokens<'_>, rows: bool) -> Result<(Rows, usize), usize> {
    let mut out = Rows::default();
    let depth = 1;
    loop {
        let t = ts.next_solid().ok_or(depth)?;
        let t = match t.kind() {
            TokenKind::RightSquareBracket => return Ok((out, t.span().start())),
            _ if rows && t.kind() == TokenKind::LeftSquareBracket => {
                numbers(ts, &mut out.data).map_err(|d| d + depth)?;
                out.ends.push(out.data.len());
                ts.next_solid().ok_or(depth)?
            }
            TokenKind::Atom | TokenKind::Dot if !rows => {
                let (x, after) = scalar(ts, t).ok_or(depth)?;
                out.data.push(x);
                out.ends.push(out.data.len());
                after
            }
            _ => return Err(depth + open_of(t.kind())),
        };
        match t.kind() {
            TokenKind::Comma => {}
            TokenKind::RightSquareBracket => return Ok((out, t.span().start())),
            k => return Err(depth + open_of(k)),
        }
    }
}

/// Brackets a token opens (for the depth where a scan stopped).
fn open_of(k: TokenKind) -> usize {
    matches!(
        k,
        TokenKind::LeftSquareBracket | TokenKind::LeftCurlyBracket
    ) as usize
}

/// A row of numbers (after its `[`), appended to `data`; on anything else
/// the depth (inside the row) where it stopped.
fn numbers(ts: &mut Tokens<'_>, data: &mut Vec<f64>) -> Result<(), usize> {
    let depth = 1;
    loop {
        let t = ts.next_solid().ok_or(depth)?;
        let after = match t.kind() {
            TokenKind::RightSquareBracket => return Ok(()),
            TokenKind::Atom | TokenKind::Dot => {
                let (x, after) = scalar(ts, t).ok_or(depth)?;
                data.push(x);
                after
            }
            k => return Err(depth + open_of(k)),
        };
        match after.kind() {
            TokenKind::Comma => {}
            TokenKind::RightSquareBracket => return Ok(()),
            k => return Err(depth + open_of(k)),
        }
    }
}

/// A number starting at `first` (an atom or dot) as `toml` reads it into an
/// `f64`, and the next solid token after it; `None` if `toml` would read
/// something else there (or refuse it).
fn scalar(ts: &mut Tokens<'_>, first: Token) -> Option<(f64, Token)> {
    let start = first.span().start();
    let mut end = first.span().end();
    while matches!(ts.peek_kind(), TokenKind::Atom | TokenKind::Dot) {
        end = ts.next().span().end();
    }
    // `toml` joins an atom after whitespace to the scalar (a date and time);
    // not a number.
    if ts.peek_kind() == TokenKind::Whitespace {
        ts.next();
        if ts.peek_kind() == TokenKind::Atom {
            return None;
        }
    }
    let after = ts.next_solid()?;
    let raw = ts.src.get(Span::new_unchecked(start, end))?;
    let mut decoded: Cow<'_, str> = Cow::Borrowed("");
    let mut err: Option<ParseError> = None;
    let kind = raw.decode_scalar(&mut decoded, &mut err);
    if err.is_some() {
        return None;
    }
    let x = match kind {
        toml_parser::decoder::ScalarKind::Float => {
            // As `toml`'s `DeFloat::to_f64`: an overflow to ±∞ is refused.
            let f: f64 = decoded.parse().ok()?;
            if f.is_infinite() && !decoded.contains("inf") {
                return None;
            }
            f
        }
        // As `toml`'s integer into serde's `f64`: `visit_i64`, else `visit_u64`.
        toml_parser::decoder::ScalarKind::Integer(radix) => {
            match i64::from_str_radix(&decoded, radix.value()) {
                Ok(i) => i as f64,
                Err(_) => u64::from_str_radix(&decoded, radix.value()).ok()? as f64,
            }
        }
        _ => return None,
    };
    Some((x, after))
}

fn store(out: &mut Prescan, slot: Slot, rows: Rows) {
    match slot {
        Slot::Reference => out.reference = Some(rows),
        Slot::InitialState => out.initial_state = Some(rows),
        Slot::InitialHeading => out.initial_heading = Some(rows.data),
        Slot::Change(k) => out.changes[k] = Some(rows),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parsed(text: &str) -> toml::Value {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn taken_numbers_have_the_bits_toml_gives() {
        let text = "name = \"x\"\n[simulation]\n# rows\nreference = [ [1.5, -0.25e-3], # c\n  \
                    [+1_000, 0x1F],\n [inf, -0.0] , [5e300, 1e-320], ]\ninitial_heading = [0.1, 2]\n\
                    t_final = 1.0\n[[simulation.reference_change]]\nat = 1.0\nreference = []\n\
                    [[simulation.reference_change]]\nat = 2.0\nreference = [[3]]\n";
        let p = scan(text);
        let blank = p.text.as_deref().expect("taken");
        assert_eq!(blank.len(), text.len());
        assert_eq!(blank.lines().count(), text.lines().count());
        let v = parsed(text);
        let rows = p.reference.unwrap().into_rows();
        let want: Vec<Vec<f64>> = v["simulation"]["reference"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| {
                        x.as_float()
                            .unwrap_or_else(|| x.as_integer().unwrap() as f64)
                    })
                    .collect()
            })
            .collect();
        assert_eq!(rows.len(), 4);
        for (a, b) in rows.iter().flatten().zip(want.iter().flatten()) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        assert_eq!(p.initial_heading.unwrap(), vec![0.1, 2.0]);
        assert_eq!(p.changes.len(), 2);
        assert_eq!(p.changes[0].as_ref().unwrap().len(), 0);
        assert_eq!(p.changes[1].as_ref().unwrap().len(), 1);
        // The rest parses as before, the taken keys as empty arrays.
        let b = parsed(blank);
        assert_eq!(b["simulation"]["t_final"], v["simulation"]["t_final"]);
        assert_eq!(b["simulation"]["reference"].as_array().unwrap().len(), 0);
    }

    #[test]
    fn unusual_forms_take_nothing_out() {
        for text in [
            "[simulation]\nreference = [[1.0, \"a\"]]\n",
            "[simulation]\nreference = [[1.0, 2.0] [3.0]]\n",
            "[simulation]\nreference = [[1979-05-27 07:32:00]]\n",
            "[simulation]\nreference = [[1.0], {a = 1}]\n",
            "[simulation]\nreference = [[1e999]]\n",
            "[simulation]\nreference = [[1.0]] # \u{7f}\n",
            "simulation.reference = [[1.0]]\n",
            "[graph]\nreference = [[1.0]]\n",
        ] {
            let p = scan(text);
            assert!(p.text.is_none() && p.reference.is_none(), "{text}");
            assert!(p.parse_bytes > 0.0);
        }
    }

    #[test]
    fn the_estimate_counts_what_is_left() {
        let rows: String = (0..1000).map(|_| "[0.5, 1.0],").collect();
        let inline = format!("[simulation]\nreference = [{rows}]\n");
        let kept = format!("[simulation]\nzzz = [{rows}]\n");
        let (a, b) = (scan(&inline), scan(&kept));
        assert!(a.text.is_some() && b.text.is_none());
        // 1000 rows of 10 tokens and 3 values each are left in `kept` only.
        assert!(b.parse_bytes - a.parse_bytes >= 1000.0 * (10.0 * 72.0 + 3.0 * 64.0) * 0.99);
    }
}
