//! Figures made of panels: world-coordinate axes with ticks and labels, heat maps on one
//! colour scale with a labelled colour bar, lines, arrows, markers and a legend, drawn with the
//! bundled pixel font. Each example uses a part of it.
#![allow(dead_code)]

use std::error::Error as StdError;
use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{colour, text, text_width};

/// Text and frame colour.
pub const INK: RGBColor = RGBColor(230, 230, 230);
/// Background colour.
pub const PAPER: RGBColor = RGBColor(24, 24, 28);

/// The result of drawing.
pub type Drawn<T = ()> = Result<T, Box<dyn StdError>>;

/// A figure: a drawing area with a title and a subtitle.
pub struct Figure<'a> {
    /// The drawing area.
    pub area: DrawingArea<BitMapBackend<'a>, Shift>,
    /// Its size in pixels.
    pub size: (i32, i32),
}

impl<'a> Figure<'a> {
    /// A blank figure of `size` pixels written to `path` by [`Figure::finish`], with a
    /// centred title (and a subtitle under it, if not empty).
    pub fn new(path: &'a Path, size: (u32, u32), title: &str, subtitle: &str) -> Drawn<Self> {
        let area = BitMapBackend::new(path, size).into_drawing_area();
        area.fill(&PAPER)?;
        let (w, h) = (size.0 as i32, size.1 as i32);
        text(
            &area,
            ((w - text_width(title, 3)) / 2, 14),
            title,
            3,
            INK,
            false,
        )?;
        if !subtitle.is_empty() {
            text(
                &area,
                ((w - text_width(subtitle, 2)) / 2, 46),
                subtitle,
                2,
                INK,
                false,
            )?;
        }
        Ok(Figure { area, size: (w, h) })
    }

    /// A figure on an area already drawn on, of `size` pixels.
    pub fn on(area: DrawingArea<BitMapBackend<'a>, Shift>, size: (i32, i32)) -> Self {
        Figure { area, size }
    }

    /// Writes the picture.
    pub fn finish(self) -> Drawn {
        self.area.present()?;
        Ok(())
    }

    /// A vertical colour bar at `(x, y)`, `height` pixels tall, from `lo` (bottom) to `hi`
    /// (top), with `ticks` labelled values and a label along it.
    pub fn colour_bar(
        &self,
        (x, y): (i32, i32),
        height: i32,
        (lo, hi): (f64, f64),
        ticks: usize,
        label: &str,
    ) -> Drawn {
        for s in 0..height.max(1) {
            let t = 1.0 - s as f64 / height.max(1) as f64;
            self.area.draw(&Rectangle::new(
                [(x, y + s), (x + 24, y + s + 1)],
                colour(t).filled(),
            ))?;
        }
        self.area
            .draw(&Rectangle::new([(x, y), (x + 24, y + height)], INK))?;
        let ticks = ticks.max(2);
        let mut widest = 0;
        for k in 0..ticks {
            let f = k as f64 / (ticks - 1) as f64;
            let ty = y + height - (f * height as f64).round() as i32;
            self.area
                .draw(&PathElement::new(vec![(x + 24, ty), (x + 30, ty)], INK))?;
            let s = number(lo + f * (hi - lo));
            widest = widest.max(text_width(&s, 2));
            text(&self.area, (x + 34, ty - 7), &s, 2, INK, false)?;
        }
        text(
            &self.area,
            (x + 44 + widest, y + (height + text_width(label, 2)) / 2),
            label,
            2,
            INK,
            true,
        )
    }

    /// A legend row at `(x, y)`: each entry's marker, then its label.
    pub fn legend(&self, (x, y): (i32, i32), entries: &[(Mark, &str)]) -> Drawn {
        let mut lx = x;
        for (mark, label) in entries {
            mark.draw(&self.area, (lx + 13, y + 7), 7)?;
            text(&self.area, (lx + 34, y), label, 2, INK, false)?;
            lx += 34 + text_width(label, 2) + 36;
        }
        Ok(())
    }
}

/// A legend or plot marker. Each keeps one meaning across the panels of a figure.
#[derive(Clone, Copy, Debug)]
pub enum Mark {
    /// An open circle.
    Circle(RGBColor),
    /// An open triangle.
    Triangle(RGBColor),
    /// A filled square.
    Square(RGBColor),
    /// An open square.
    Frame(RGBColor),
    /// A cross.
    Cross(RGBColor),
    /// A line segment (for paths).
    Line(RGBColor),
    /// An arrow (for directions).
    Arrow(RGBColor),
    /// An outlined rectangle (for boxes of the world).
    Outline(RGBColor),
}

impl Mark {
    /// Draws the marker centred at `(x, y)` with radius `r` pixels.
    pub fn draw(
        self,
        area: &DrawingArea<BitMapBackend<'_>, Shift>,
        (x, y): (i32, i32),
        r: i32,
    ) -> Drawn {
        match self {
            Mark::Circle(c) => area.draw(&Circle::new((x, y), r, c.stroke_width(3)))?,
            Mark::Triangle(c) => area.draw(&PathElement::new(
                vec![(x, y - r), (x + r, y + r), (x - r, y + r), (x, y - r)],
                c.stroke_width(3),
            ))?,
            Mark::Square(c) => area.draw(&Rectangle::new(
                [(x - r, y - r), (x + r, y + r)],
                c.filled(),
            ))?,
            Mark::Frame(c) => area.draw(&Rectangle::new(
                [(x - r, y - r), (x + r, y + r)],
                c.stroke_width(2),
            ))?,
            Mark::Cross(c) => {
                area.draw(&PathElement::new(
                    vec![(x - r, y - r), (x + r, y + r)],
                    c.stroke_width(3),
                ))?;
                area.draw(&PathElement::new(
                    vec![(x - r, y + r), (x + r, y - r)],
                    c.stroke_width(3),
                ))?
            }
            Mark::Line(c) => area.draw(&PathElement::new(
                vec![(x - 2 * r, y), (x + r, y)],
                c.stroke_width(3),
            ))?,
            Mark::Arrow(c) => arrow(area, (x - r - 4, y), (x + r + 4, y), c)?,
            Mark::Outline(c) => area.draw(&Rectangle::new(
                [(x - r - 6, y - r), (x + r + 6, y + r)],
                c.stroke_width(2),
            ))?,
        }
        Ok(())
    }
}

/// An arrow from `a` to `b` (pixels) with a small head.
pub fn arrow(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    a: (i32, i32),
    b: (i32, i32),
    c: RGBColor,
) -> Drawn {
    area.draw(&PathElement::new(vec![a, b], c.stroke_width(2)))?;
    let (dx, dy) = ((b.0 - a.0) as f64, (b.1 - a.1) as f64);
    let n = (dx * dx + dy * dy).sqrt();
    if n > 0.0 {
        let (ux, uy) = (dx / n, dy / n);
        let h = (n * 0.4).clamp(3.0, 7.0);
        for s in [-1.0, 1.0] {
            let tip = (
                b.0 - (h * (ux - s * 0.6 * uy)).round() as i32,
                b.1 - (h * (uy + s * 0.6 * ux)).round() as i32,
            );
            area.draw(&PathElement::new(vec![b, tip], c.stroke_width(2)))?;
        }
    }
    Ok(())
}

/// A number for a tick label: few digits, no trailing zeros.
pub fn number(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    let s = if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 0.01 {
        format!("{v:.2}")
    } else {
        format!("{v:.1e}")
    };
    if s.contains('.') && !s.contains('e') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// A panel: a rectangle of pixels showing the world rectangle `x` by `y` (metres), with a
/// title above, ticks and axis labels.
pub struct Panel {
    /// Top-left pixel.
    pub origin: (i32, i32),
    /// Size in pixels.
    pub size: (i32, i32),
    /// World range along x.
    pub x: (f64, f64),
    /// World range along y.
    pub y: (f64, f64),
}

impl Panel {
    /// A panel at `origin`, `width` pixels wide, showing `x` by `y` at equal scale.
    pub fn new(origin: (i32, i32), width: i32, x: (f64, f64), y: (f64, f64)) -> Self {
        let height = (width as f64 * (y.1 - y.0) / (x.1 - x.0)).round() as i32;
        Panel {
            origin,
            size: (width, height.max(1)),
            x,
            y,
        }
    }

    /// The pixel of a world point.
    pub fn px(&self, x: f64, y: f64) -> (i32, i32) {
        let fx = (x - self.x.0) / (self.x.1 - self.x.0);
        let fy = (y - self.y.0) / (self.y.1 - self.y.0);
        (
            self.origin.0 + (fx * self.size.0 as f64).round() as i32,
            self.origin.1 + self.size.1 - (fy * self.size.1 as f64).round() as i32,
        )
    }

    /// Whether a world point is inside the panel.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        (self.x.0..=self.x.1).contains(&x) && (self.y.0..=self.y.1).contains(&y)
    }

    /// Fills the panel with `value(x, y)` in [0, 1] through the colour map, on `nx` by `ny`
    /// cells.
    pub fn heat(
        &self,
        f: &Figure<'_>,
        (nx, ny): (usize, usize),
        value: impl Fn(f64, f64) -> f64,
    ) -> Drawn {
        let (dx, dy) = (
            (self.x.1 - self.x.0) / nx as f64,
            (self.y.1 - self.y.0) / ny as f64,
        );
        for j in 0..ny {
            for i in 0..nx {
                let (x0, y0) = (self.x.0 + i as f64 * dx, self.y.0 + j as f64 * dy);
                let t = value(x0 + 0.5 * dx, y0 + 0.5 * dy);
                let (a, b) = (self.px(x0, y0 + dy), self.px(x0 + dx, y0));
                f.area.draw(&Rectangle::new([a, b], colour(t).filled()))?;
            }
        }
        Ok(())
    }

    /// A polyline through world points (clipped to the panel by dropping outside points).
    pub fn line(&self, f: &Figure<'_>, points: &[(f64, f64)], c: RGBColor, width: u32) -> Drawn {
        let px: Vec<(i32, i32)> = points
            .iter()
            .filter(|p| self.contains(p.0, p.1))
            .map(|p| self.px(p.0, p.1))
            .collect();
        if px.len() > 1 {
            f.area.draw(&PathElement::new(px, c.stroke_width(width)))?;
        }
        Ok(())
    }

    /// The outline of a world rectangle.
    pub fn outline(&self, f: &Figure<'_>, lo: (f64, f64), hi: (f64, f64), c: RGBColor) -> Drawn {
        f.area.draw(&Rectangle::new(
            [self.px(lo.0, hi.1), self.px(hi.0, lo.1)],
            c.stroke_width(2),
        ))?;
        Ok(())
    }

    /// A marker at a world point (if inside the panel).
    pub fn mark(&self, f: &Figure<'_>, at: (f64, f64), m: Mark, r: i32) -> Drawn {
        if self.contains(at.0, at.1) {
            m.draw(&f.area, self.px(at.0, at.1), r)?;
        }
        Ok(())
    }

    /// An arrow from a world point along a world direction of `length` pixels.
    pub fn arrow(
        &self,
        f: &Figure<'_>,
        at: (f64, f64),
        dir: (f64, f64),
        length: f64,
        c: RGBColor,
    ) -> Drawn {
        let n = (dir.0 * dir.0 + dir.1 * dir.1).sqrt();
        if n == 0.0 || !self.contains(at.0, at.1) {
            return Ok(());
        }
        let a = self.px(at.0, at.1);
        let b = (
            a.0 + (length * dir.0 / n).round() as i32,
            a.1 - (length * dir.1 / n).round() as i32,
        );
        arrow(&f.area, a, b, c)
    }

    /// The frame, ticks every `tick` metres labelled in centimetres, axis labels and a title.
    pub fn frame(
        &self,
        f: &Figure<'_>,
        title: &str,
        x_label: &str,
        y_label: &str,
        tick: f64,
    ) -> Drawn {
        self.frame_scaled(f, title, (x_label, y_label), tick, 100.0)
    }

    /// [`Panel::frame`] with tick labels of `scale` times the world value (1 for cells).
    pub fn frame_scaled(
        &self,
        f: &Figure<'_>,
        title: &str,
        (x_label, y_label): (&str, &str),
        tick: f64,
        scale: f64,
    ) -> Drawn {
        let (ox, oy) = self.origin;
        let (w, h) = self.size;
        f.area
            .draw(&Rectangle::new([(ox, oy), (ox + w, oy + h)], INK))?;
        let ticks = |lo: f64, hi: f64| {
            let first = (lo / tick).ceil() as i64;
            let last = (hi / tick + 1e-9).floor() as i64;
            (first..=last).map(move |k| k as f64 * tick)
        };
        for v in ticks(self.x.0, self.x.1) {
            let (tx, ty) = self.px(v, self.y.0);
            f.area
                .draw(&PathElement::new(vec![(tx, ty), (tx, ty + 6)], INK))?;
            let s = format!("{:.0}", v * scale);
            text(
                &f.area,
                (tx - text_width(&s, 2) / 2, ty + 10),
                &s,
                2,
                INK,
                false,
            )?;
        }
        for v in ticks(self.y.0, self.y.1) {
            let (lx, ly) = self.px(self.x.0, v);
            f.area
                .draw(&PathElement::new(vec![(lx - 6, ly), (lx, ly)], INK))?;
            let s = format!("{:.0}", v * scale);
            text(
                &f.area,
                (lx - 10 - text_width(&s, 2), ly - 7),
                &s,
                2,
                INK,
                false,
            )?;
        }
        text(
            &f.area,
            (ox + (w - text_width(x_label, 2)) / 2, oy + h + 32),
            x_label,
            2,
            INK,
            false,
        )?;
        text(
            &f.area,
            (ox - 66, oy + (h + text_width(y_label, 2)) / 2),
            y_label,
            2,
            INK,
            true,
        )?;
        text(
            &f.area,
            (ox + (w - text_width(title, 2)) / 2, oy - 24),
            title,
            2,
            INK,
            false,
        )
    }
}

/// Equal panels in rows and columns under a figure's title: each `width` pixels wide, showing
/// the world rectangle `x` by `y` at equal scale, `gap` pixels apart (room for the tick
/// labels, axis labels and titles).
pub struct PanelGrid {
    rows: usize,
    cols: usize,
    width: i32,
    height: i32,
    gap: (i32, i32),
    x: (f64, f64),
    y: (f64, f64),
}

impl PanelGrid {
    /// Left margin (for the first column's axis labels) and top margin (for the title).
    const MARGIN: (i32, i32) = (100, 110);

    /// A grid of `rows` by `cols` panels.
    pub fn new(
        (rows, cols): (usize, usize),
        width: i32,
        (x, y): ((f64, f64), (f64, f64)),
        gap: (i32, i32),
    ) -> Self {
        let height = Panel::new((0, 0), width, x, y).size.1;
        PanelGrid {
            rows,
            cols,
            width,
            height,
            gap,
            x,
            y,
        }
    }

    /// The figure's size in pixels, with a line for a legend at the bottom.
    pub fn size(&self) -> (u32, u32) {
        let (l, t) = Self::MARGIN;
        (
            (l + self.cols as i32 * (self.width + self.gap.0)) as u32,
            (t + self.rows as i32 * (self.height + self.gap.1) + 40) as u32,
        )
    }

    /// Where the legend goes: the left margin, near the bottom.
    pub fn legend_at(&self) -> (i32, i32) {
        (Self::MARGIN.0, self.size().1 as i32 - 34)
    }

    /// The panel in `row`, `col`.
    pub fn panel(&self, row: usize, col: usize) -> Panel {
        let (l, t) = Self::MARGIN;
        Panel::new(
            (
                l + col as i32 * (self.width + self.gap.0),
                t + row as i32 * (self.height + self.gap.1),
            ),
            self.width,
            self.x,
            self.y,
        )
    }
}
