//! The figures' files: the embedded font, atomic PNG and SVG output, and the errors naming
//! the file.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use crate::io::StagedFile;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use super::PlotError;

/// The only font family used: DejaVu Sans, registered under this name.
pub(super) const FONT: &str = "sans-serif";

static FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Registers the embedded font with plotters (once per process).
pub(super) fn ensure_font(path: &Path) -> Result<(), PlotError> {
    static ONCE: Once = Once::new();
    static OK: AtomicBool = AtomicBool::new(false);
    ONCE.call_once(|| {
        // "serif" and "monospace" are a safety net for any plotters default that is not
        // sans-serif; this module itself only asks for "sans-serif".
        let ok = ["sans-serif", "serif", "monospace"]
            .iter()
            .all(|family| register_font(family, FontStyle::Normal, FONT_BYTES).is_ok());
        OK.store(ok, Ordering::SeqCst);
    });
    if OK.load(Ordering::SeqCst) {
        Ok(())
    } else {
        Err(PlotError::Font {
            path: path.to_path_buf(),
        })
    }
}

// ------------------------------------------------------------------------------------------
// Files
// ------------------------------------------------------------------------------------------

/// `stem` with `.ext` appended (an existing extension-like suffix of the stem is kept).
pub(super) fn with_ext(stem: &Path, ext: &str) -> PathBuf {
    let mut s: OsString = stem.as_os_str().to_owned();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}

pub(super) fn io_err(path: &Path, source: std::io::Error) -> PlotError {
    PlotError::Io {
        path: path.to_path_buf(),
        source,
    }
}

pub(super) fn render_err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError::Render {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// A temporary sibling of a destination file ([`crate::io::StagedFile`]), removed on drop
/// unless persisted; its name keeps the destination's extension last, since plotters' PNG writer
/// picks the format from it.
pub(super) struct TempFile(StagedFile);

impl TempFile {
    pub(super) fn new(target: &Path) -> Result<TempFile, PlotError> {
        StagedFile::new(target)
            .map(TempFile)
            .map_err(|e| io_err(target, e))
    }

    pub(super) fn path(&self) -> &Path {
        self.0.path()
    }

    /// Flushes the temporary file to disk and renames it onto the destination.
    pub(super) fn persist(self) -> Result<(), PlotError> {
        let target = self.0.destination().to_path_buf();
        self.0.commit().map_err(|e| io_err(&target, e))
    }
}

/// Writes `bytes` to `target` atomically (temporary sibling, then rename).
pub(super) fn write_atomic(target: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    crate::io::write_atomic(target, bytes).map_err(|e| io_err(target, e))
}

/// The result of drawing on a backend.
pub(super) type DrawResult<DB> =
    Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// A static figure that can be drawn on any backend.
pub(super) trait Figure {
    /// Size in pixels.
    fn size(&self) -> (u32, u32);
    /// Draws the whole figure on `root` (already filled white).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB>;
}

/// Renders `fig` to `<stem>.png` and `<stem>.svg`, both atomically.
pub(super) fn save_png_svg<F: Figure>(stem: &Path, fig: &F) -> Result<(), PlotError> {
    let png = with_ext(stem, "png");
    let svg = with_ext(stem, "svg");
    ensure_font(&png)?;
    let size = fig.size();

    let tmp_png = TempFile::new(&png)?;
    {
        let root = BitMapBackend::new(tmp_png.path(), size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| render_err(&png, e))?;
        fig.draw(&root).map_err(|e| render_err(&png, e))?;
        root.present().map_err(|e| render_err(&png, e))?;
    }

    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| render_err(&svg, e))?;
        fig.draw(&root).map_err(|e| render_err(&svg, e))?;
        root.present().map_err(|e| render_err(&svg, e))?;
    }

    tmp_png.persist()?;
    write_atomic(&svg, text.as_bytes())
}
