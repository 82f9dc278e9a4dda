//! Shaded-relief maps of a DEM with overlays (feasible cells, sites, paths), as PNG bytes.
//!
//! Method: Horn's (1981) 3 × 3 gradient and Lambertian shading
//! `I = cos(z)·cos(s) + sin(z)·sin(s)·cos(a − φ)` (z the sun's zenith angle, s the slope, a
//! the sun azimuth and φ the downslope aspect), grey levels 0–255; holes (and cells whose
//! stencil touches one) are black. Pixel (0, 0) is cell (0, 0): north up, east right.

use crate::dem::Dem;

/// An RGB map image on the DEM grid (row-major, 3 bytes per pixel).
#[derive(Debug, Clone, PartialEq)]
pub struct MapImage {
    /// Width (= DEM columns).
    pub width: usize,
    /// Height (= DEM rows).
    pub height: usize,
    /// RGB bytes.
    pub rgb: Vec<u8>,
}

/// Shaded relief of the DEM, sun at `azimuth` (clockwise from north) and `elevation`
/// (radians), grey.
pub fn hillshade(dem: &Dem, azimuth: f64, elevation: f64) -> MapImage {
    let (rows, cols) = (dem.rows(), dem.cols());
    let cell = dem.cell();
    let zen = std::f64::consts::FRAC_PI_2 - elevation;
    let mut rgb = vec![0u8; rows * cols * 3];
    for r in 0..rows {
        for c in 0..cols {
            let at = |dr: isize, dc: isize| {
                let i = (r as isize + dr).clamp(0, rows as isize - 1) as usize;
                let j = (c as isize + dc).clamp(0, cols as isize - 1) as usize;
                dem.at(i, j) as f64
            };
            // dh/dy (east) and dh/dx (north: rows run south, so −d/dr).
            let dhe = ((at(-1, 1) + 2.0 * at(0, 1) + at(1, 1))
                - (at(-1, -1) + 2.0 * at(0, -1) + at(1, -1)))
                / (8.0 * cell);
            let dhn = ((at(-1, -1) + 2.0 * at(-1, 0) + at(-1, 1))
                - (at(1, -1) + 2.0 * at(1, 0) + at(1, 1)))
                / (8.0 * cell);
            let v = if dhe.is_finite() && dhn.is_finite() {
                let slope = dhe.hypot(dhn).atan();
                // Downslope direction, clockwise from north.
                let aspect = (-dhe).atan2(-dhn);
                let i =
                    zen.cos() * slope.cos() + zen.sin() * slope.sin() * (azimuth - aspect).cos();
                (i.clamp(0.0, 1.0) * 230.0 + 25.0) as u8
            } else {
                0
            };
            rgb[(r * cols + c) * 3..(r * cols + c) * 3 + 3].fill(v);
        }
    }
    MapImage {
        width: cols,
        height: rows,
        rgb,
    }
}

impl MapImage {
    /// Blends `colour` into pixel `(r, c)` with weight `alpha` (0–1); off-image is ignored.
    pub fn blend(&mut self, r: isize, c: isize, colour: [u8; 3], alpha: f64) {
        if r < 0 || c < 0 || r as usize >= self.height || c as usize >= self.width {
            return;
        }
        let k = (r as usize * self.width + c as usize) * 3;
        for i in 0..3 {
            let v = self.rgb[k + i] as f64 * (1.0 - alpha) + colour[i] as f64 * alpha;
            self.rgb[k + i] = v.round().clamp(0.0, 255.0) as u8;
        }
    }

    /// A filled disc of radius `rad` pixels.
    pub fn disc(&mut self, r: f64, c: f64, rad: f64, colour: [u8; 3]) {
        let n = rad.ceil() as isize;
        for dr in -n..=n {
            for dc in -n..=n {
                if ((dr * dr + dc * dc) as f64) <= rad * rad {
                    self.blend(
                        r.round() as isize + dr,
                        c.round() as isize + dc,
                        colour,
                        1.0,
                    );
                }
            }
        }
    }

    /// A line of width `rad·2 + 1` pixels.
    pub fn line(&mut self, a: [f64; 2], b: [f64; 2], rad: f64, colour: [u8; 3]) {
        let n = ((b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil() as usize).max(1);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            self.disc(
                a[0] + t * (b[0] - a[0]),
                a[1] + t * (b[1] - a[1]),
                rad,
                colour,
            );
        }
    }

    /// PNG bytes.
    ///
    /// # Errors
    /// The encoder's message.
    pub fn to_png(&self) -> Result<Vec<u8>, String> {
        use image::ImageEncoder;
        let mut out = Vec::new();
        image::codecs::png::PngEncoder::new(&mut out)
            .write_image(
                &self.rgb,
                self.width as u32,
                self.height as u32,
                image::ExtendedColorType::Rgb8,
            )
            .map_err(|e| e.to_string())?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::Georef;

    #[test]
    fn a_slope_facing_the_sun_is_brighter() {
        let g = Georef {
            north_edge: 1.0,
            west_edge: 0.0,
            cell: 0.1,
        };
        // Rising to the east: faces west. Sun in the west is brighter than sun in the east.
        let dem = Dem::from_fn(10, 10, g, |_, y| Some(0.5 * y)).unwrap();
        let w = hillshade(&dem, 1.5 * std::f64::consts::PI, 0.5);
        let e = hillshade(&dem, 0.5 * std::f64::consts::PI, 0.5);
        assert!(w.rgb[5 * 30 + 15] > e.rgb[5 * 30 + 15]);
        let png = w.to_png().unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
}
