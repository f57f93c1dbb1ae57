//! Triangle meshes and the parametric builders (cuboid, frustum/cylinder, sphere, grid) from
//! which every object is made. Triangles wind counter-clockwise seen from outside (the
//! builders enforce it against the intended outward normal), texture coordinates are in
//! metres divided by the texture's repeat length, so textures have a physical scale.

use nalgebra::{Isometry3, Point3, Vector3};

/// A triangle mesh in its object frame (metres), with per-vertex normals and texture coordinates.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions, object frame, metres.
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals, object frame.
    pub normals: Vec<[f32; 3]>,
    /// Texture coordinates (1.0 = one texture repeat).
    pub uvs: Vec<[f32; 2]>,
    /// Triangles as vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

fn v3(p: Vector3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

impl Mesh {
    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    fn push_vertex(&mut self, p: Vector3<f64>, n: Vector3<f64>, uv: [f64; 2]) -> u32 {
        let i = self.positions.len() as u32;
        self.positions.push(v3(p));
        self.normals.push(v3(n.normalize()));
        self.uvs.push([uv[0] as f32, uv[1] as f32]);
        i
    }

    /// Adds triangle `(a, b, c)`, flipped if needed so that it faces along `outward`.
    fn push_triangle(&mut self, a: u32, b: u32, c: u32, outward: Vector3<f64>) {
        let p = |i: u32| {
            let q = self.positions[i as usize];
            Vector3::new(f64::from(q[0]), f64::from(q[1]), f64::from(q[2]))
        };
        let n = (p(b) - p(a)).cross(&(p(c) - p(a)));
        if n.dot(&outward) >= 0.0 {
            self.triangles.push([a, b, c]);
        } else {
            self.triangles.push([a, c, b]);
        }
    }

    /// A flat quad `a b c d` (in order around its boundary) facing `normal`; texture
    /// coordinates are the corners' coordinates along `u_axis`/`v_axis` over `repeat_m`.
    fn quad(
        &mut self,
        corners: [Vector3<f64>; 4],
        normal: Vector3<f64>,
        u_axis: Vector3<f64>,
        v_axis: Vector3<f64>,
        repeat_m: f64,
    ) {
        let idx = corners.map(|c| {
            self.push_vertex(
                c,
                normal,
                [c.dot(&u_axis) / repeat_m, c.dot(&v_axis) / repeat_m],
            )
        });
        self.push_triangle(idx[0], idx[1], idx[2], normal);
        self.push_triangle(idx[0], idx[2], idx[3], normal);
    }

    /// An axis-aligned box centred at the origin with edge lengths `size_m`, flat-shaded faces.
    pub fn cuboid(size_m: [f64; 3], repeat_m: f64) -> Self {
        let mut m = Self::default();
        let h = Vector3::new(size_m[0], size_m[1], size_m[2]) / 2.0;
        for axis in 0..3 {
            for sign in [-1.0, 1.0] {
                let mut n = Vector3::zeros();
                n[axis] = sign;
                let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
                let mut e1 = Vector3::zeros();
                e1[a1] = h[a1];
                let mut e2 = Vector3::zeros();
                e2[a2] = h[a2];
                let c = n.component_mul(&h);
                let mut ua = Vector3::zeros();
                ua[a1] = 1.0;
                let mut va = Vector3::zeros();
                va[a2] = 1.0;
                // Long faces get u along their longest axis so wood grain runs lengthwise.
                if h[a2] > h[a1] {
                    std::mem::swap(&mut ua, &mut va);
                }
                m.quad(
                    [c - e1 - e2, c + e1 - e2, c + e1 + e2, c - e1 + e2],
                    n,
                    ua,
                    va,
                    repeat_m,
                );
            }
        }
        m
    }

    /// A frustum along +z from `z = 0` (radius `r0_m`) to `z = length_m` (radius `r1_m`),
    /// smooth sides and flat caps (a cap of radius 0 is omitted). `segments >= 3`.
    pub fn frustum(r0_m: f64, r1_m: f64, length_m: f64, segments: u32, repeat_m: f64) -> Self {
        let mut m = Self::default();
        let segments = segments.max(3);
        let slope = (r0_m - r1_m) / length_m.max(1e-9);
        let r_mean = 0.5 * (r0_m + r1_m);
        let ring: Vec<(f64, f64)> = (0..=segments)
            .map(|i| {
                let a = f64::from(i) / f64::from(segments) * std::f64::consts::TAU;
                (a.cos(), a.sin())
            })
            .collect();
        let mut side = Vec::new();
        for &(c, s) in &ring {
            let n = Vector3::new(c, s, slope);
            let u = (c.atan2(-s) + std::f64::consts::PI) * r_mean / repeat_m;
            let a = m.push_vertex(Vector3::new(r0_m * c, r0_m * s, 0.0), n, [u, 0.0]);
            let b = m.push_vertex(
                Vector3::new(r1_m * c, r1_m * s, length_m),
                n,
                [u, length_m / repeat_m],
            );
            side.push((a, b));
        }
        for i in 0..segments as usize {
            let (a0, b0) = side[i];
            let (a1, b1) = side[i + 1];
            let (c, s) = ring[i];
            let out = Vector3::new(c, s, 0.0);
            m.push_triangle(a0, a1, b1, out);
            m.push_triangle(a0, b1, b0, out);
        }
        for (z, r, nz) in [(0.0, r0_m, -1.0), (length_m, r1_m, 1.0)] {
            if r <= 0.0 {
                continue;
            }
            let n = Vector3::new(0.0, 0.0, nz);
            let centre = m.push_vertex(Vector3::new(0.0, 0.0, z), n, [0.5, 0.5]);
            let rim: Vec<u32> = ring
                .iter()
                .map(|&(c, s)| {
                    m.push_vertex(
                        Vector3::new(r * c, r * s, z),
                        n,
                        [r * c / repeat_m, r * s / repeat_m],
                    )
                })
                .collect();
            for i in 0..segments as usize {
                m.push_triangle(centre, rim[i], rim[i + 1], n);
            }
        }
        m
    }

    /// A cylinder along +z from 0 to `length_m`.
    pub fn cylinder(radius_m: f64, length_m: f64, segments: u32, repeat_m: f64) -> Self {
        Self::frustum(radius_m, radius_m, length_m, segments, repeat_m)
    }

    /// A UV sphere centred at the origin.
    pub fn sphere(radius_m: f64, segments: u32, repeat_m: f64) -> Self {
        let mut m = Self::default();
        let (seg, rings) = (segments.max(4), (segments / 2).max(3));
        let mut grid = Vec::new();
        for j in 0..=rings {
            let phi = f64::from(j) / f64::from(rings) * std::f64::consts::PI;
            let mut row = Vec::new();
            for i in 0..=seg {
                let th = f64::from(i) / f64::from(seg) * std::f64::consts::TAU;
                let n = Vector3::new(phi.sin() * th.cos(), phi.sin() * th.sin(), phi.cos());
                let uv = [th * radius_m / repeat_m, phi * radius_m / repeat_m];
                row.push((m.push_vertex(n * radius_m, n, uv), n));
            }
            grid.push(row);
        }
        for j in 0..rings as usize {
            for i in 0..seg as usize {
                let (a, na) = grid[j][i];
                let (b, _) = grid[j][i + 1];
                let (c, _) = grid[j + 1][i + 1];
                let (d, nd) = grid[j + 1][i];
                let out = na + nd;
                if j > 0 {
                    m.push_triangle(a, b, c, out);
                }
                if j + 1 < rings as usize {
                    m.push_triangle(a, c, d, out);
                }
            }
        }
        m
    }

    /// A capsule along +z from 0 to `length_m` (cylinder with hemispherical ends).
    pub fn capsule(radius_m: f64, length_m: f64, segments: u32, repeat_m: f64) -> Self {
        let mut m = Self::frustum(radius_m, radius_m, length_m, segments, repeat_m);
        let s = Self::sphere(radius_m, segments, repeat_m);
        m.append(&s, &Isometry3::identity());
        m.append(&s, &Isometry3::translation(0.0, 0.0, length_m));
        m
    }

    /// A flat `size_x_m x size_y_m` rectangle in the z = 0 plane facing +z, split into an
    /// `nx x ny` grid (so per-vertex lighting resolves spotlights), centred at the origin.
    pub fn grid(size_x_m: f64, size_y_m: f64, nx: u32, ny: u32, repeat_m: f64) -> Self {
        let mut m = Self::default();
        let (nx, ny) = (nx.max(1), ny.max(1));
        let n = Vector3::z();
        for j in 0..=ny {
            for i in 0..=nx {
                let x = (f64::from(i) / f64::from(nx) - 0.5) * size_x_m;
                let y = (f64::from(j) / f64::from(ny) - 0.5) * size_y_m;
                m.push_vertex(Vector3::new(x, y, 0.0), n, [x / repeat_m, y / repeat_m]);
            }
        }
        let at = |i: u32, j: u32| j * (nx + 1) + i;
        for j in 0..ny {
            for i in 0..nx {
                m.push_triangle(at(i, j), at(i + 1, j), at(i + 1, j + 1), n);
                m.push_triangle(at(i, j), at(i + 1, j + 1), at(i, j + 1), n);
            }
        }
        m
    }

    /// Appends `other`, transformed by `this_from_other`.
    pub fn append(&mut self, other: &Mesh, this_from_other: &Isometry3<f64>) {
        let base = self.positions.len() as u32;
        for ((p, n), uv) in other.positions.iter().zip(&other.normals).zip(&other.uvs) {
            let q =
                this_from_other * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let r = this_from_other.rotation
                * Vector3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2]));
            self.positions.push(v3(q.coords));
            self.normals.push(v3(r));
            self.uvs.push(*uv);
        }
        self.triangles
            .extend(other.triangles.iter().map(|t| t.map(|i| i + base)));
    }

    /// The mesh transformed by `this_from_other`.
    pub fn transformed(&self, this_from_other: &Isometry3<f64>) -> Self {
        let mut m = Self::default();
        m.append(self, this_from_other);
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every triangle of a closed convex mesh centred at `c` faces away from `c`.
    fn faces_outward(m: &Mesh, c: Vector3<f64>) -> bool {
        m.triangles.iter().all(|t| {
            let p = |i: u32| {
                let q = m.positions[i as usize];
                Vector3::new(f64::from(q[0]), f64::from(q[1]), f64::from(q[2]))
            };
            let n = (p(t[1]) - p(t[0])).cross(&(p(t[2]) - p(t[0])));
            let centroid = (p(t[0]) + p(t[1]) + p(t[2])) / 3.0;
            n.dot(&(centroid - c)) > -1e-12
        })
    }

    #[test]
    fn builders_wind_outward() {
        assert!(faces_outward(
            &Mesh::cuboid([0.1, 0.2, 0.3], 0.1),
            Vector3::zeros()
        ));
        assert!(faces_outward(
            &Mesh::cylinder(0.02, 0.2, 12, 0.1),
            Vector3::new(0.0, 0.0, 0.1)
        ));
        assert!(faces_outward(
            &Mesh::sphere(0.05, 12, 0.1),
            Vector3::zeros()
        ));
        assert_eq!(Mesh::cuboid([1.0; 3], 1.0).triangle_count(), 12);
        assert_eq!(Mesh::grid(1.0, 1.0, 4, 3, 1.0).triangle_count(), 24);
    }
}
