//! Parameters shared by every settings struct: the one validation error ([`ParamError`]), the
//! range checks that build it, and the field descriptions the configuration file is written
//! from ([`Schema`], filled by [`schema!`](crate::schema!) from the fields' own doc comments).
//!
//! The settings structs are the configuration file's schema: each derives serde with
//! `#[serde(deny_unknown_fields, default)]`, takes its defaults from [`Default`], checks its
//! ranges in one `validate()` returning [`ParamError`], and is declared inside [`schema!`](crate::schema!), so
//! adding a knob means adding one documented field (plus its default and its check).

/// A parameter outside its allowed range: the field's path (`tolerance`, prefixed by the
/// enclosing tables with [`ParamError::within`], e.g. `solver.tolerance`), the value, what is
/// allowed, and for a bound set by another field that field's path and value.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("`{path}` = {value}: expected {expected}{}", .bound.as_ref().map_or(String::new(), |b| format!(" {} = {}", b.0, b.1)))]
pub struct ParamError {
    /// Full path of the field (`solver.tolerance`, `scenario.input_lower[0]`).
    pub path: String,
    /// The rejected value, as TOML writes it.
    pub value: String,
    /// What is allowed (`a finite number > 0`).
    pub expected: String,
    /// The field whose value bounds this one (path, value), when the bound is another field's.
    /// (Boxed: it is rare, and every `Result` carrying this error pays for its size.)
    pub bound: Option<Box<(String, String)>>,
}

impl ParamError {
    /// An error at `path`.
    pub fn new(path: impl Into<String>, value: impl Into<String>, expected: &str) -> Self {
        let (path, value, expected) = (path.into(), value.into(), expected.into());
        Self {
            path,
            value,
            expected,
            bound: None,
        }
    }

    /// With a bound set by the field `path` (a sibling, given relative to the same table).
    pub fn bounded_by(mut self, path: impl Into<String>, value: f64) -> Self {
        self.bound = Some(Box::new((path.into(), fmt_f64(value))));
        self
    }

    /// The error seen from the table `prefix` (`solver` makes `tolerance` `solver.tolerance`).
    pub fn within(mut self, prefix: &str) -> Self {
        self.path = format!("{prefix}.{}", self.path);
        if let Some(bound) = &mut self.bound {
            bound.0 = format!("{prefix}.{}", bound.0);
        }
        self
    }
}

/// A float as TOML writes it (`nan`, `inf`, `-inf`, shortest round-trip digits otherwise).
pub fn fmt_f64(v: f64) -> String {
    match v {
        v if v.is_nan() => "nan".into(),
        v if v.is_infinite() => if v > 0.0 { "inf" } else { "-inf" }.into(),
        v => format!("{v:?}"),
    }
}

/// `Ok` if `ok`, else the error `name = value: expected …`.
pub fn check(ok: bool, name: &str, value: f64, expected: &str) -> Result<(), ParamError> {
    match ok {
        true => Ok(()),
        false => Err(ParamError::new(name, fmt_f64(value), expected)),
    }
}

/// A duration `value` \[s\] that is a whole number of `step`s (within 1e-9); `steps` names
/// them in the message ("simulation", "control"). Returns how many.
pub fn whole_steps(name: &str, value: f64, step: f64, steps: &str) -> Result<usize, ParamError> {
    let n = value / step;
    let expected = format!(
        "a whole number of {steps} steps of {} s (within 1e-9)",
        fmt_f64(step)
    );
    check((n - n.round()).abs() <= 1e-9, name, value, &expected)?;
    Ok(n.round() as usize)
}

/// A finite number.
pub fn finite(name: &str, v: f64) -> Result<(), ParamError> {
    check(v.is_finite(), name, v, "a finite number")
}

/// A finite number `> 0`.
pub fn positive(name: &str, v: f64) -> Result<(), ParamError> {
    check(v.is_finite() && v > 0.0, name, v, "a finite number > 0")
}

/// A finite number `>= 0`.
pub fn non_negative(name: &str, v: f64) -> Result<(), ParamError> {
    check(v.is_finite() && v >= 0.0, name, v, "a finite number >= 0")
}

/// A finite variance `> 0` \[s²\].
pub fn variance(name: &str, v: f64) -> Result<(), ParamError> {
    check(
        v.is_finite() && v > 0.0,
        name,
        v,
        "a finite variance > 0 [s²]",
    )
}

/// An integer in `lo..=hi`.
pub fn count(name: &str, v: u64, lo: u64, hi: u64) -> Result<(), ParamError> {
    let expected = format!("an integer in {lo}..={hi}");
    let ok = (lo..=hi).contains(&v);
    ok.then_some(())
        .ok_or_else(|| ParamError::new(name, v.to_string(), &expected))
}

/// A seed TOML can hold (`0..=i64::MAX`).
pub fn seed(name: &str, v: u64) -> Result<(), ParamError> {
    count(name, v, 0, i64::MAX as u64)
}

/// `f` on every entry, the path naming the entry (`name[i]`).
pub fn each(
    name: &str,
    v: &[f64],
    f: fn(&str, f64) -> Result<(), ParamError>,
) -> Result<(), ParamError> {
    v.iter()
        .enumerate()
        .try_for_each(|(i, x)| f(&format!("{name}[{i}]"), *x))
}

/// 1-based line and column (in characters) of byte `pos` of `text` (for toml's error spans).
pub fn line_column(text: &str, pos: usize) -> (usize, usize) {
    let bytes = &text.as_bytes()[..pos.min(text.len())];
    let line_start = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let line = bytes.iter().filter(|&&b| b == b'\n').count() + 1;
    let column = bytes[line_start..]
        .iter()
        .filter(|&&b| b & 0xC0 != 0x80)
        .count()
        + 1;
    (line, column)
}

/// toml's error as one line: `line L, column C: message` (its own text spans several lines).
pub fn toml_error_line(text: &str, e: &toml::de::Error) -> String {
    let message = e.message().trim().replace('\n', " ");
    match e.span().map(|s| line_column(text, s.start)) {
        Some((l, c)) => format!("line {l}, column {c}: {message}"),
        None => message,
    }
}

/// One field of a settings struct as the configuration file shows it.
#[derive(Debug)]
pub struct Field {
    /// Its key in the file (the serde name).
    pub key: &'static str,
    /// Its doc comment, line by line: meaning, unit, allowed range.
    pub doc: &'static [&'static str],
    /// The fields of its table, when its value is one (empty for a plain value).
    pub table: &'static [Field],
    /// An `Option` without a default value: the file shows it commented out.
    pub optional: bool,
    /// Its fields are the enclosing table's (`#[serde(flatten)]`-like).
    pub flatten: bool,
}

/// A type whose values the configuration file holds: a table's [`Field`]s, or a plain value.
pub trait Schema {
    /// The fields, in file order (empty for a plain value).
    const FIELDS: &'static [Field] = &[];
    /// An `Option` (a key that may be absent).
    const OPTIONAL: bool = false;
}

macro_rules! plain {
    ($($t:ty),*) => { $(impl Schema for $t {})* };
}
plain!(f64, usize, u64, bool, std::time::Duration);
impl<const N: usize> Schema for [f64; N] {}
impl Schema for Vec<String> {}
impl<T: Schema> Schema for Option<T> {
    const OPTIONAL: bool = true;
}

/// Declares a settings struct (re-emitted unchanged) and its [`Schema`]: every field's key (its
/// name, or `#[serde(rename = "…")]` as the first serde attribute), its doc comment, its
/// table; `#[serde(flatten)]` marks a field whose table is the enclosing one. The file shows
/// the fields its serialized default holds (plus optional ones), so `#[serde(skip)]` fields do
/// not appear.
#[macro_export]
macro_rules! schema {
    ($(#[$a:meta])* $v:vis struct $name:ident {
        $($(#[$($fa:tt)*])* $fv:vis $field:ident : $ty:ty),* $(,)?
    }) => {
        $(#[$a])* $v struct $name { $($(#[$($fa)*])* $fv $field: $ty,)* }
        impl $crate::param::Schema for $name {
            const FIELDS: &'static [$crate::param::Field] = &[$(
                $crate::param::Field {
                    key: $crate::schema!(@key stringify!($field); $(#[$($fa)*])*),
                    doc: $crate::schema!(@doc []; $(#[$($fa)*])*),
                    table: <$ty as $crate::param::Schema>::FIELDS,
                    optional: <$ty as $crate::param::Schema>::OPTIONAL,
                    flatten: $crate::schema!(@flag flatten; $(#[$($fa)*])*),
                }
            ),*];
        }
    };
    (@key $k:expr;) => { $k };
    (@key $k:expr; #[serde(rename = $r:literal $($x:tt)*)] $($rest:tt)*) => { $r };
    (@key $k:expr; #[$($x:tt)*] $($rest:tt)*) => { $crate::schema!(@key $k; $($rest)*) };
    (@doc [$($d:expr),*];) => { &[$($d),*] };
    (@doc [$($d:expr),*]; #[doc = $l:literal] $($rest:tt)*) => { $crate::schema!(@doc [$($d,)* $l]; $($rest)*) };
    (@doc [$($d:expr),*]; #[$($x:tt)*] $($rest:tt)*) => { $crate::schema!(@doc [$($d),*]; $($rest)*) };
    (@flag $f:ident;) => { false };
    (@flag flatten; #[serde(flatten $($x:tt)*)] $($rest:tt)*) => { true };
    (@flag $f:ident; #[$($x:tt)*] $($rest:tt)*) => { $crate::schema!(@flag $f; $($rest)*) };
}
