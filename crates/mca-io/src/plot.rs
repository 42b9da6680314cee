//! Small line plots written as PNG, with no font files and no system
//! libraries: a raster canvas, a built-in 5×7 pixel font for axis labels,
//! and a PNG encoder (zlib via the pure-Rust miniz_oxide).

use std::path::Path;

/// An RGB colour.
pub type Rgb = [u8; 3];

/// A raster image.
pub struct Canvas {
    /// Width [px].
    pub width: usize,
    /// Height [px].
    pub height: usize,
    pixels: Vec<u8>,
}

// 5×7 glyphs, one string of 5 characters per row ('#' = ink).
const GLYPHS: &[(char, [&str; 7])] = &[
    (
        '0',
        [
            " ### ", "#   #", "#  ##", "# # #", "##  #", "#   #", " ### ",
        ],
    ),
    (
        '1',
        [
            "  #  ", " ##  ", "  #  ", "  #  ", "  #  ", "  #  ", " ### ",
        ],
    ),
    (
        '2',
        [
            " ### ", "#   #", "    #", "   # ", "  #  ", " #   ", "#####",
        ],
    ),
    (
        '3',
        [
            " ### ", "#   #", "    #", "  ## ", "    #", "#   #", " ### ",
        ],
    ),
    (
        '4',
        [
            "   # ", "  ## ", " # # ", "#  # ", "#####", "   # ", "   # ",
        ],
    ),
    (
        '5',
        [
            "#####", "#    ", "#### ", "    #", "    #", "#   #", " ### ",
        ],
    ),
    (
        '6',
        [
            " ### ", "#    ", "#    ", "#### ", "#   #", "#   #", " ### ",
        ],
    ),
    (
        '7',
        [
            "#####", "    #", "   # ", "  #  ", " #   ", " #   ", " #   ",
        ],
    ),
    (
        '8',
        [
            " ### ", "#   #", "#   #", " ### ", "#   #", "#   #", " ### ",
        ],
    ),
    (
        '9',
        [
            " ### ", "#   #", "#   #", " ####", "    #", "    #", " ### ",
        ],
    ),
    (
        '.',
        [
            "     ", "     ", "     ", "     ", "     ", " ##  ", " ##  ",
        ],
    ),
    (
        ',',
        [
            "     ", "     ", "     ", "     ", " ##  ", "  #  ", " #   ",
        ],
    ),
    (
        '-',
        [
            "     ", "     ", "     ", "#####", "     ", "     ", "     ",
        ],
    ),
    (
        '+',
        [
            "     ", "  #  ", "  #  ", "#####", "  #  ", "  #  ", "     ",
        ],
    ),
    (
        '/',
        [
            "    #", "    #", "   # ", "  #  ", " #   ", "#    ", "#    ",
        ],
    ),
    (
        '[',
        [
            " ### ", " #   ", " #   ", " #   ", " #   ", " #   ", " ### ",
        ],
    ),
    (
        ']',
        [
            " ### ", "   # ", "   # ", "   # ", "   # ", "   # ", " ### ",
        ],
    ),
    (
        '(',
        [
            "   # ", "  #  ", " #   ", " #   ", " #   ", "  #  ", "   # ",
        ],
    ),
    (
        ')',
        [
            " #   ", "  #  ", "   # ", "   # ", "   # ", "  #  ", " #   ",
        ],
    ),
    (
        ':',
        [
            "     ", " ##  ", " ##  ", "     ", " ##  ", " ##  ", "     ",
        ],
    ),
    (
        'a',
        [
            "     ", "     ", " ### ", "    #", " ####", "#   #", " ####",
        ],
    ),
    (
        'c',
        [
            "     ", "     ", " ### ", "#    ", "#    ", "#    ", " ### ",
        ],
    ),
    (
        'd',
        [
            "    #", "    #", " ####", "#   #", "#   #", "#   #", " ####",
        ],
    ),
    (
        'e',
        [
            "     ", "     ", " ### ", "#   #", "#####", "#    ", " ### ",
        ],
    ),
    (
        'f',
        [
            "  ## ", " #   ", "#### ", " #   ", " #   ", " #   ", " #   ",
        ],
    ),
    (
        'i',
        [
            "  #  ", "     ", " ##  ", "  #  ", "  #  ", "  #  ", " ### ",
        ],
    ),
    (
        'l',
        [
            " ##  ", "  #  ", "  #  ", "  #  ", "  #  ", "  #  ", " ### ",
        ],
    ),
    (
        'm',
        [
            "     ", "     ", "## # ", "# # #", "# # #", "# # #", "# # #",
        ],
    ),
    (
        'n',
        [
            "     ", "     ", "# ## ", "##  #", "#   #", "#   #", "#   #",
        ],
    ),
    (
        'o',
        [
            "     ", "     ", " ### ", "#   #", "#   #", "#   #", " ### ",
        ],
    ),
    (
        'p',
        [
            "     ", "     ", "#### ", "#   #", "#### ", "#    ", "#    ",
        ],
    ),
    (
        'q',
        [
            "     ", "     ", " ####", "#   #", " ####", "    #", "    #",
        ],
    ),
    (
        'z',
        [
            "     ", "     ", "#####", "   # ", "  #  ", " #   ", "#####",
        ],
    ),
    (
        'j',
        [
            "   # ", "     ", "  ## ", "   # ", "   # ", "#  # ", " ##  ",
        ],
    ),
    (
        'r',
        [
            "     ", "     ", "# ## ", "##  #", "#    ", "#    ", "#    ",
        ],
    ),
    (
        's',
        [
            "     ", "     ", " ####", "#    ", " ### ", "    #", "#### ",
        ],
    ),
    (
        't',
        [
            " #   ", " #   ", "#### ", " #   ", " #   ", " #  #", "  ## ",
        ],
    ),
    (
        'u',
        [
            "     ", "     ", "#   #", "#   #", "#   #", "#  ##", " ## #",
        ],
    ),
    (
        'x',
        [
            "     ", "     ", "#   #", " # # ", "  #  ", " # # ", "#   #",
        ],
    ),
    (
        'h',
        [
            "#    ", "#    ", "# ## ", "##  #", "#   #", "#   #", "#   #",
        ],
    ),
    (
        'g',
        [
            "     ", " ####", "#   #", "#   #", " ####", "    #", " ### ",
        ],
    ),
    (
        'y',
        [
            "     ", "     ", "#   #", "#   #", " ####", "    #", " ### ",
        ],
    ),
    (
        'v',
        [
            "     ", "     ", "#   #", "#   #", "#   #", " # # ", "  #  ",
        ],
    ),
    (
        'k',
        [
            "#    ", "#    ", "#  # ", "# #  ", "##   ", "# #  ", "#  # ",
        ],
    ),
    (
        'b',
        [
            "#    ", "#    ", "# ## ", "##  #", "#   #", "#   #", "#### ",
        ],
    ),
    (
        'w',
        [
            "     ", "     ", "#   #", "#   #", "# # #", "# # #", " # # ",
        ],
    ),
    (
        'E',
        [
            "#####", "#    ", "#    ", "#### ", "#    ", "#    ", "#####",
        ],
    ),
    (
        'S',
        [
            " ####", "#    ", "#    ", " ### ", "    #", "    #", "#### ",
        ],
    ),
    (
        'T',
        [
            "#####", "  #  ", "  #  ", "  #  ", "  #  ", "  #  ", "  #  ",
        ],
    ),
    (
        '=',
        [
            "     ", "     ", "#####", "     ", "#####", "     ", "     ",
        ],
    ),
    (
        ',',
        [
            "     ", "     ", "     ", "     ", "     ", "  #  ", " #   ",
        ],
    ),
    (
        '%',
        [
            "##   ", "##  #", "   # ", "  #  ", " #   ", "#  ##", "   ##",
        ],
    ),
    (
        'D',
        [
            "#### ", "#   #", "#   #", "#   #", "#   #", "#   #", "#### ",
        ],
    ),
    (
        'F',
        [
            "#####", "#    ", "#    ", "#### ", "#    ", "#    ", "#    ",
        ],
    ),
    (
        'I',
        [
            " ### ", "  #  ", "  #  ", "  #  ", "  #  ", "  #  ", " ### ",
        ],
    ),
    (
        'P',
        [
            "#### ", "#   #", "#   #", "#### ", "#    ", "#    ", "#    ",
        ],
    ),
    (
        'M',
        [
            "#   #", "## ##", "# # #", "#   #", "#   #", "#   #", "#   #",
        ],
    ),
];

impl Canvas {
    /// A white canvas.
    pub fn new(width: usize, height: usize) -> Canvas {
        Canvas {
            width,
            height,
            pixels: vec![255; width * height * 3],
        }
    }

    /// Set one pixel (ignored outside the canvas).
    pub fn put(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let k = 3 * (y as usize * self.width + x as usize);
            self.pixels[k..k + 3].copy_from_slice(&c);
        }
    }

    /// A line from (x0, y0) to (x1, y1), `w` pixels wide.
    pub fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, w: i64, c: Rgb) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for s in 0..=n {
            let f = s as f64 / n as f64;
            let (x, y) = (
                (x0 + f * (x1 - x0)).round() as i64,
                (y0 + f * (y1 - y0)).round() as i64,
            );
            for dx in -(w / 2)..=(w / 2) {
                for dy in -(w / 2)..=(w / 2) {
                    self.put(x + dx, y + dy, c);
                }
            }
        }
    }

    /// A filled disc marker of radius `r`.
    pub fn disc(&mut self, x: f64, y: f64, r: f64, c: Rgb) {
        let ri = r.ceil() as i64;
        for dx in -ri..=ri {
            for dy in -ri..=ri {
                if ((dx * dx + dy * dy) as f64) <= r * r {
                    self.put(x.round() as i64 + dx, y.round() as i64 + dy, c);
                }
            }
        }
    }

    /// Text with its top-left corner at (x, y), `scale` pixels per font
    /// pixel; characters without a glyph leave a gap.
    pub fn text(&mut self, x: f64, y: f64, s: &str, scale: i64, c: Rgb) {
        let mut cx = x.round() as i64;
        for ch in s.chars() {
            if let Some((_, g)) = GLYPHS.iter().find(|(k, _)| *k == ch) {
                for (row, bits) in g.iter().enumerate() {
                    for (col, b) in bits.chars().enumerate() {
                        if b == '#' {
                            for a in 0..scale {
                                for bb in 0..scale {
                                    self.put(
                                        cx + col as i64 * scale + a,
                                        y.round() as i64 + row as i64 * scale + bb,
                                        c,
                                    );
                                }
                            }
                        }
                    }
                }
            }
            cx += 6 * scale;
        }
    }

    /// Width of `s` in pixels at `scale`.
    pub fn text_width(s: &str, scale: i64) -> f64 {
        (s.chars().count() as i64 * 6 * scale) as f64
    }

    /// Encode as PNG (8-bit RGB, zlib-compressed).
    pub fn png(&self) -> Vec<u8> {
        let mut raw = Vec::with_capacity((self.width * 3 + 1) * self.height);
        for y in 0..self.height {
            raw.push(0);
            raw.extend_from_slice(&self.pixels[3 * y * self.width..3 * (y + 1) * self.width]);
        }
        let z = miniz_oxide::deflate::compress_to_vec_zlib(&raw, 6);
        let mut out = vec![0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
        let mut ihdr = Vec::new();
        ihdr.extend_from_slice(&(self.width as u32).to_be_bytes());
        ihdr.extend_from_slice(&(self.height as u32).to_be_bytes());
        ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
        chunk(&mut out, b"IHDR", &ihdr);
        chunk(&mut out, b"IDAT", &z);
        chunk(&mut out, b"IEND", &[]);
        out
    }
}

fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 == 1 {
                0xedb8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    let mut body = kind.to_vec();
    body.extend_from_slice(data);
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc32(&body).to_be_bytes());
}

/// A series of a plot: points joined by lines, or markers.
pub struct Series {
    /// (x, y) values.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub color: Rgb,
    /// Markers instead of a line.
    pub markers: bool,
    /// Legend text.
    pub label: String,
}

fn nice_label(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if (1e-3..1e4).contains(&a) {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.0e}")
    }
}

/// Plot series with a logarithmic x axis and a linear y axis to a PNG file.
pub fn log_x_plot(
    path: &Path,
    series: &[Series],
    x_label: &str,
    y_label: &str,
) -> std::io::Result<()> {
    plot(path, series, x_label, y_label, true)
}

/// Plot series on linear axes (both from 0 unless the data go below) to a
/// PNG file.
pub fn linear_plot(
    path: &Path,
    series: &[Series],
    x_label: &str,
    y_label: &str,
) -> std::io::Result<()> {
    plot(path, series, x_label, y_label, false)
}

/// A tick step of about a sixth of `span`: 1, 2 or 5 times a power of ten.
fn tick_step(span: f64) -> f64 {
    let raw = span / 6.0;
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(raw)
}

fn plot(
    path: &Path,
    series: &[Series],
    x_label: &str,
    y_label: &str,
    log_x: bool,
) -> std::io::Result<()> {
    let (w, h) = (900usize, 560usize);
    let (l, r, t, b) = (90.0, 30.0, 30.0, 80.0);
    let mut cv = Canvas::new(w, h);
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(|p| (p.0 > 0.0 || !log_x) && p.0.is_finite() && p.1.is_finite())
        .collect();
    let (xmin, xmax) = all.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.0), b.max(p.0))
    });
    let (d0, d1) = if log_x {
        (
            xmin.log10().floor(),
            xmax.log10().ceil().max(xmin.log10().floor() + 1.0),
        )
    } else {
        let x0 = xmin.min(0.0);
        let x1 = if xmax > x0 { xmax } else { x0 + 1.0 };
        (x0, x1 + 0.02 * (x1 - x0))
    };
    let ymax = all.iter().fold(0.0f64, |m, p| m.max(p.1)) * 1.08;
    let lowest = all.iter().fold(f64::INFINITY, |m, p| m.min(p.1));
    // Negative data get the same margin below as positive data above.
    let ymin = if lowest < 0.0 {
        lowest * 1.08
    } else {
        lowest.min(0.0) * 0.95
    };
    let (pw, ph) = (w as f64 - l - r, h as f64 - t - b);
    let px = |x: f64| {
        let u = if log_x { x.log10() } else { x };
        l + (u - d0) / (d1 - d0) * pw
    };
    let py = |y: f64| t + ph - (y - ymin) / (ymax - ymin) * ph;
    let grey = [200, 200, 200];
    let black = [0, 0, 0];
    let x_ticks: Vec<f64> = if log_x {
        (d0 as i64..=d1 as i64)
            .map(|d| 10f64.powi(d as i32))
            .collect()
    } else {
        let s = tick_step(d1 - d0);
        let first = (d0 / s).ceil() as i64;
        let last = (d1 / s).floor() as i64;
        (first..=last).map(|k| k as f64 * s).collect()
    };
    for xv in x_ticks {
        let x = px(xv);
        cv.line(x, t, x, t + ph, 1, grey);
        let s = nice_label(xv);
        cv.text(
            x - Canvas::text_width(&s, 2) / 2.0,
            t + ph + 10.0,
            &s,
            2,
            black,
        );
    }
    let step = tick_step(ymax - ymin);
    let mut y = (ymin / step).ceil() * step;
    while y <= ymax {
        cv.line(l, py(y), l + pw, py(y), 1, grey);
        let s = nice_label(y);
        cv.text(
            l - 10.0 - Canvas::text_width(&s, 2),
            py(y) - 7.0,
            &s,
            2,
            black,
        );
        y += step;
    }
    cv.line(l, t, l, t + ph, 2, black);
    cv.line(l, t + ph, l + pw, t + ph, 2, black);
    for s in series {
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .filter(|p| (p.0 > 0.0 || !log_x) && p.0.is_finite() && p.1.is_finite())
            .map(|p| (px(p.0), py(p.1)))
            .collect();
        if s.markers {
            for p in &pts {
                cv.disc(p.0, p.1, 6.0, s.color);
            }
        } else {
            for w2 in pts.windows(2) {
                cv.line(w2[0].0, w2[0].1, w2[1].0, w2[1].1, 3, s.color);
            }
        }
    }
    cv.text(
        l + pw / 2.0 - Canvas::text_width(x_label, 2) / 2.0,
        h as f64 - 35.0,
        x_label,
        2,
        black,
    );
    cv.text(10.0, t - 22.0, y_label, 2, black);
    for (k, s) in series.iter().filter(|s| !s.label.is_empty()).enumerate() {
        let (x, y) = (l + 20.0, t + 15.0 + 22.0 * k as f64);
        if s.markers {
            cv.disc(x + 10.0, y + 7.0, 6.0, s.color);
        } else {
            cv.line(x, y + 7.0, x + 20.0, y + 7.0, 3, s.color);
        }
        cv.text(x + 30.0, y, &s.label, 2, black);
    }
    crate::atomic::write_atomic(path, &cv.png())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_has_a_valid_signature_and_chunk_crcs() {
        let mut c = Canvas::new(10, 4);
        c.line(0.0, 0.0, 9.0, 3.0, 1, [255, 0, 0]);
        let png = c.png();
        assert_eq!(&png[..8], &[0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a]);
        // Walk the chunks and check each CRC.
        let mut k = 8;
        let mut kinds = Vec::new();
        while k < png.len() {
            let len = u32::from_be_bytes(png[k..k + 4].try_into().unwrap()) as usize;
            let body = &png[k + 4..k + 8 + len];
            let crc = u32::from_be_bytes(png[k + 8 + len..k + 12 + len].try_into().unwrap());
            assert_eq!(crc, crc32(body));
            kinds.push(String::from_utf8_lossy(&body[..4]).into_owned());
            k += 12 + len;
        }
        assert_eq!(kinds, ["IHDR", "IDAT", "IEND"]);
    }

    #[test]
    fn crc_of_a_known_string() {
        assert_eq!(crc32(b"123456789"), 0xcbf4_3926);
    }
}
