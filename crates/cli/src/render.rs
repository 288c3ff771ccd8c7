//! `structure.png`: a picture of the structure from two viewpoints side by side, drawn by a small
//! software rasterizer (no GPU, no window).
//!
//! Each view is an orthographic projection along a direction given by azimuth and elevation
//! ([`VIEWS`]: from the front left, a little above, and from the back right, higher), scaled so
//! that the whole structure fits with a margin (both views at one scale). Triangles are filled
//! with a z-buffer and shaded flat: Lambert with a light from over the viewer's left shoulder plus
//! a little ambient light, lit from whichever side faces the viewer. The background is white.

use std::io::Write;

use anyhow::Context;
use nalgebra::{Point3, Vector3};

use cairn_planner::{Stone, TriMesh};
use nalgebra::Isometry3;

/// Width and height of one view, pixels.
pub const VIEW_SIZE: (usize, usize) = (480, 400);
/// The viewpoints: azimuth (from +x towards +y) and elevation, degrees.
pub const VIEWS: [(f64, f64); 2] = [(-60.0, 22.0), (125.0, 38.0)];
/// Light that reaches every face, as a fraction of full brightness.
pub const AMBIENT: f64 = 0.22;
/// The background colour.
pub const BACKGROUND: [u8; 3] = [255, 255, 255];
/// Fraction of each view left empty around the structure (each side).
const MARGIN: f64 = 0.06;

/// An RGB picture, rows top to bottom.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Picture {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `3 · width · height` bytes, row after row.
    pub rgb: Vec<u8>,
}

impl Picture {
    /// The colour at column `x`, row `y`.
    #[cfg(test)]
    pub fn at(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (y * self.width + x);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// The picture as a PNG file.
    pub fn png(&self) -> anyhow::Result<Vec<u8>> {
        let mut out = Vec::new();
        {
            let mut encoder = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            encoder.set_compression(png::Compression::High);
            let mut writer = encoder.write_header().context("encoding the PNG")?;
            writer.write_image_data(&self.rgb).context("encoding the PNG")?;
            writer.finish().context("encoding the PNG")?;
        }
        out.flush()?;
        Ok(out)
    }
}

/// A camera looking along `-towards` (from the direction `towards`, a unit vector).
struct View {
    right: Vector3<f64>,
    up: Vector3<f64>,
    towards: Vector3<f64>,
}

impl View {
    fn new(azimuth_deg: f64, elevation_deg: f64) -> View {
        let (a, e) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
        let towards = Vector3::new(e.cos() * a.cos(), e.cos() * a.sin(), e.sin());
        let right = Vector3::new(-a.sin(), a.cos(), 0.0);
        let up = towards.cross(&right);
        View { right, up, towards }
    }

    /// Screen coordinates (right, up) and depth (larger is nearer) of a point.
    fn project(&self, p: &Point3<f64>) -> [f64; 3] {
        [p.coords.dot(&self.right), p.coords.dot(&self.up), p.coords.dot(&self.towards)]
    }

    /// Direction to the light: over the viewer's left shoulder.
    fn light(&self) -> Vector3<f64> {
        (-0.45 * self.right + 0.6 * self.up + 0.75 * self.towards).normalize()
    }
}

/// The `structure.png` of placed stones (stone and pose, world from canonical), each in its colour
/// (linear RGB in \[0, 1\]).
pub fn placed_png(
    placed: &[(&Stone, Isometry3<f64>)],
    colours: &[[f64; 3]],
) -> anyhow::Result<Vec<u8>> {
    let meshes: Vec<(TriMesh, [f64; 3])> = placed
        .iter()
        .zip(colours)
        .map(|((stone, pose), colour)| {
            let mut mesh = stone.mesh.mesh().clone();
            mesh.vertices.iter_mut().for_each(|v| *v = pose * *v);
            (mesh, *colour)
        })
        .collect();
    render(&meshes).png()
}

/// Draws world-space `meshes` (metres, z up), each in one linear-RGB colour in \[0, 1\], from the
/// [`VIEWS`] side by side. An empty scene gives a blank picture.
pub fn render(meshes: &[(TriMesh, [f64; 3])]) -> Picture {
    render_views(meshes, &VIEWS, VIEW_SIZE)
}

/// [`render`] with given viewpoints (azimuth, elevation in degrees) and view size.
pub fn render_views(
    meshes: &[(TriMesh, [f64; 3])],
    views: &[(f64, f64)],
    (width, height): (usize, usize),
) -> Picture {
    let total_width = width * views.len();
    let mut picture = Picture {
        width: total_width,
        height,
        rgb: BACKGROUND.iter().copied().cycle().take(3 * total_width * height).collect(),
    };
    let cameras: Vec<View> = views.iter().map(|&(a, e)| View::new(a, e)).collect();
    // One scale for all views: the largest extent over the views.
    let mut bounds: Vec<[f64; 4]> = Vec::new();
    for camera in &cameras {
        let mut b = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
        for (mesh, _) in meshes {
            for v in &mesh.vertices {
                let [x, y, _] = camera.project(v);
                b = [b[0].min(x), b[1].max(x), b[2].min(y), b[3].max(y)];
            }
        }
        bounds.push(b);
    }
    if bounds.iter().any(|b| !(b[0] <= b[1] && b[2] <= b[3])) {
        return picture;
    }
    let usable = |n: usize| n as f64 * (1.0 - 2.0 * MARGIN);
    let scale = bounds
        .iter()
        .map(|b| {
            let sx = usable(width) / (b[1] - b[0]).max(1e-9);
            let sy = usable(height) / (b[3] - b[2]).max(1e-9);
            sx.min(sy)
        })
        .fold(f64::INFINITY, f64::min);
    let mut depth = vec![f64::NEG_INFINITY; total_width * height];
    for (k, (camera, b)) in cameras.iter().zip(&bounds).enumerate() {
        let centre = [0.5 * (b[0] + b[1]), 0.5 * (b[2] + b[3])];
        let light = camera.light();
        let to_pixel = |p: &Point3<f64>| {
            let [x, y, z] = camera.project(p);
            [
                (k * width) as f64 + 0.5 * width as f64 + (x - centre[0]) * scale,
                0.5 * height as f64 - (y - centre[1]) * scale,
                z,
            ]
        };
        for (mesh, colour) in meshes {
            let pixels: Vec<[f64; 3]> = mesh.vertices.iter().map(to_pixel).collect();
            for t in &mesh.triangles {
                let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
                let mut normal = (b - a).cross(&(c - a));
                let Some(n) = normal.try_normalize(0.0) else { continue };
                normal = if n.dot(&camera.towards) < 0.0 { -n } else { n };
                let shade = AMBIENT + (1.0 - AMBIENT) * normal.dot(&light).max(0.0);
                let rgb = colour.map(|c| (c.clamp(0.0, 1.0) * shade * 255.0).round() as u8);
                let corners = t.map(|i| pixels[i as usize]);
                fill(&mut picture, &mut depth, (k * width, (k + 1) * width), corners, rgb);
            }
        }
    }
    picture
}

/// Fills a triangle (pixel coordinates and depth) within the columns `columns`, where it is nearer
/// than what is drawn; pixel centres at half-integers.
fn fill(
    picture: &mut Picture,
    depth: &mut [f64],
    columns: (usize, usize),
    [a, b, c]: [[f64; 3]; 3],
    rgb: [u8; 3],
) {
    let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    if area.abs() < 1e-12 {
        return;
    }
    let clamp = |v: f64, lo: usize, hi: usize| (v.max(lo as f64) as usize).min(hi);
    let x0 = clamp(a[0].min(b[0]).min(c[0]).floor(), columns.0, columns.1);
    let x1 = clamp(a[0].max(b[0]).max(c[0]).ceil(), columns.0, columns.1);
    let y0 = clamp(a[1].min(b[1]).min(c[1]).floor(), 0, picture.height);
    let y1 = clamp(a[1].max(b[1]).max(c[1]).ceil(), 0, picture.height);
    let edge = |p: [f64; 3], q: [f64; 3], x: f64, y: f64| {
        ((q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0])) / area
    };
    for y in y0..y1 {
        for x in x0..x1 {
            let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
            let (wa, wb, wc) = (edge(b, c, px, py), edge(c, a, px, py), edge(a, b, px, py));
            if wa < 0.0 || wb < 0.0 || wc < 0.0 {
                continue;
            }
            let z = wa * a[2] + wb * b[2] + wc * c[2];
            let i = y * picture.width + x;
            if z > depth[i] {
                depth[i] = z;
                picture.rgb[3 * i..3 * i + 3].copy_from_slice(&rgb);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube(centre: [f64; 3], half: f64) -> TriMesh {
        let [x, y, z] = centre;
        TriMesh::cuboid(
            Point3::new(x - half, y - half, z - half),
            Point3::new(x + half, y + half, z + half),
        )
    }

    #[test]
    fn a_cube_seen_face_on_fills_the_middle_in_its_shaded_colour_and_leaves_the_corners() {
        // Looking straight down -x (azimuth 0, elevation 0) the cube is a square filling the
        // view less the margin; its +x face is lit by n·L of the fixed light.
        let red = [1.0, 0.0, 0.0];
        let picture = render_views(&[(cube([0.0; 3], 0.5), red)], &[(0.0, 0.0)], (100, 100));
        let light = View::new(0.0, 0.0).light();
        let shade = AMBIENT + (1.0 - AMBIENT) * Vector3::x().dot(&light);
        let want = [(shade * 255.0).round() as u8, 0, 0];
        assert_eq!(picture.at(50, 50), want);
        // The square covers 88 of the 100 pixels each way: 6..94.
        assert_eq!(picture.at(6, 50), want);
        assert_eq!(picture.at(93, 93), want);
        assert_eq!(picture.at(5, 50), BACKGROUND);
        for (x, y) in [(0, 0), (99, 0), (0, 99), (99, 99), (94, 50)] {
            assert_eq!(picture.at(x, y), BACKGROUND, "({x}, {y})");
        }
    }

    #[test]
    fn the_nearer_cube_hides_the_farther_and_views_sit_side_by_side() {
        // Seen from +x, a blue cube at x = 1 hides a green one behind it at x = -1 of the same
        // size; the second view, from -x, sees the green one.
        let near = (cube([1.0, 0.0, 0.0], 0.5), [0.0, 0.0, 1.0]);
        let far = (cube([-1.0, 0.0, 0.0], 0.5), [0.0, 1.0, 0.0]);
        let picture = render_views(&[near, far], &[(0.0, 0.0), (180.0, 0.0)], (60, 40));
        assert_eq!(picture.width, 120);
        let [r, g, b] = picture.at(30, 20);
        assert!(b > 0 && r == 0 && g == 0, "{:?}", [r, g, b]);
        let [r, g, b] = picture.at(90, 20);
        assert!(g > 0 && r == 0 && b == 0, "{:?}", [r, g, b]);
        // Nothing in the gap between the views.
        assert_eq!(picture.at(59, 20), BACKGROUND);
        assert_eq!(picture.at(60, 20), BACKGROUND);
    }

    #[test]
    fn the_png_decodes_to_the_picture() {
        let picture =
            render_views(&[(cube([0.0; 3], 0.5), [0.2, 0.6, 0.9])], &[(-60.0, 22.0)], (40, 30));
        let png = picture.png().unwrap();
        let decoder = png::Decoder::new(std::io::Cursor::new(png));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (40, 30));
        assert_eq!(&buf[..info.buffer_size()], &picture.rgb[..]);
    }

    #[test]
    fn nothing_to_draw_is_a_blank_picture() {
        let picture = render(&[]);
        assert_eq!(picture.width, 2 * VIEW_SIZE.0);
        assert!(picture.rgb.chunks(3).all(|p| p == BACKGROUND));
    }
}
