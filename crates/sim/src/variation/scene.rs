//! What Table 3.2's variations add to a world for a whole trial, built once from the world's
//! seed: the changed target pose, the card over a face of the tool, the card in front of a
//! face of the target, the extra object and the opposite lamp. None of them moves a task
//! part of the tool; only `change-target-*` moves the target. The ground truth's visibility
//! comes from the rendered depth, so whatever these hide the truth reports hidden; the
//! target's card is sized so that it never hides one of the target's task points.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;

use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::raster::{Lighting, Spotlight};
use crate::task::{Body, TaskScene};
use crate::texture::TextureKind;

/// Thickness of the tool's card (a sticker), metres.
pub const TOOL_CARD_THICKNESS_M: f64 = 0.001;
/// Gap between the tool's face and its card, metres (well inside the truth's 6 mm
/// visibility tolerance, so the card hides no tool point from the truth).
pub const TOOL_CARD_GAP_M: f64 = 0.001;
/// Distance from the target's face to the standing card in front of it, metres (more than
/// the truth's 6 mm visibility tolerance: what the card hides, the truth reports hidden).
pub const TARGET_CARD_GAP_M: f64 = 0.010;
/// The standing card's top stays this far below every sight line from the camera to a
/// target task point, metres.
pub const TARGET_CARD_SIGHT_MARGIN_M: f64 = 0.004;
/// A face (of the tool or the target) counts as facing the camera when the cosine between
/// its normal and the direction to the camera exceeds this.
const FACING_COS: f64 = 0.5;

/// Axis-aligned bounds of a mesh in its frame.
#[derive(Debug, Clone, Copy)]
struct Bounds {
    lo: Vector3<f64>,
    hi: Vector3<f64>,
}

impl Bounds {
    fn of(mesh: &Mesh) -> Option<Self> {
        let mut it = mesh
            .positions
            .iter()
            .map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])));
        let first = it.next()?;
        let (lo, hi) = it.fold((first, first), |(lo, hi), p| (lo.inf(&p), hi.sup(&p)));
        Some(Self { lo, hi })
    }

    fn size(&self) -> Vector3<f64> {
        self.hi - self.lo
    }

    fn centre(&self) -> Vector3<f64> {
        (self.hi + self.lo) / 2.0
    }

    /// The centre of the face with outward normal `sign` along `axis`.
    fn face_centre(&self, axis: usize, sign: f64) -> Vector3<f64> {
        let mut c = self.centre();
        c[axis] = if sign > 0.0 {
            self.hi[axis]
        } else {
            self.lo[axis]
        };
        c
    }
}

fn unit(axis: usize, sign: f64) -> Vector3<f64> {
    let mut n = Vector3::zeros();
    n[axis] = sign;
    n
}

/// Picks one of `faces` (axis, sign) facing `eye` (body frame) at random, else the one
/// facing it most.
fn pick_facing(
    faces: &[(usize, f64)],
    b: &Bounds,
    eye: &Vector3<f64>,
    rng: &mut impl Rng,
) -> Option<(usize, f64)> {
    let cos = |&(axis, sign): &(usize, f64)| {
        let to_eye = (eye - b.face_centre(axis, sign)).normalize();
        unit(axis, sign).dot(&to_eye)
    };
    let facing: Vec<(usize, f64)> = faces
        .iter()
        .copied()
        .filter(|f| cos(f) > FACING_COS)
        .collect();
    if facing.is_empty() {
        faces
            .iter()
            .copied()
            .max_by(|a, b| cos(a).total_cmp(&cos(b)))
    } else {
        Some(facing[rng.random_range(0..facing.len())])
    }
}

/// `change-target-*`: the nominal target pose moved `dist_m` on the table, in a direction
/// drawn from `rng`, and turned `turn_rad` about the vertical through its origin (the sense
/// drawn too).
pub fn changed_target(
    nominal: &Isometry3<f64>,
    dist_m: f64,
    turn_rad: f64,
    rng: &mut impl Rng,
) -> Isometry3<f64> {
    let heading = rng.random_range(0.0..std::f64::consts::TAU);
    let sense = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let t = nominal.translation.vector + Vector3::new(heading.cos(), heading.sin(), 0.0) * dist_m;
    Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_scaled_axis(Vector3::z() * (sense * turn_rad)) * nominal.rotation,
    )
}

/// `tool-occlusion`: a sticker over one face of the tool's largest part (by bounding box:
/// the block, the plug, the peg, the hammer's handle, the screwdriver's handle, the flap),
/// in the tool frame. The face is a side face (one of the bottom and top where the part is
/// flat) facing the camera at the goal, drawn from `rng`; the sticker covers it but a
/// margin (12% of each side, at least 2 mm), so the face's edges and corners stay bare.
pub fn tool_card(
    task: &TaskScene,
    world_from_goal: &Isometry3<f64>,
    eye_world: &Point3<f64>,
    rng: &mut impl Rng,
) -> Result<Mesh> {
    let score = |b: &Bounds| {
        let s = b.size();
        let vol = s.x * s.y * s.z;
        let area = (s.x * s.y).max(s.y * s.z).max(s.x * s.z);
        vol + 1e-6 * area
    };
    let b = task
        .tool
        .parts
        .iter()
        .filter_map(|(m, _, _)| Bounds::of(m))
        .max_by(|a, c| score(a).total_cmp(&score(c)))
        .ok_or_else(|| unsupported(task, "tool-occlusion: the tool has no mesh"))?;
    let faces_of = |side: bool| -> Vec<(usize, f64)> {
        (0..3)
            .filter(|&axis| (axis != 2) == side)
            .filter(|&axis| (0..3).all(|k| k == axis || b.size()[k] >= 0.006))
            .flat_map(|axis| [(axis, -1.0), (axis, 1.0)])
            .collect()
    };
    let mut faces = faces_of(true);
    if faces.is_empty() {
        faces = faces_of(false);
    }
    let eye = (world_from_goal.inverse() * eye_world).coords;
    let (axis, sign) = pick_facing(&faces, &b, &eye, rng)
        .ok_or_else(|| unsupported(task, "tool-occlusion: the tool has no face to cover"))?;
    let mut size = b.size().map(|e| e - 2.0 * (0.12 * e).max(0.002));
    size[axis] = TOOL_CARD_THICKNESS_M;
    let centre = b.face_centre(axis, sign)
        + unit(axis, sign) * (TOOL_CARD_GAP_M + TOOL_CARD_THICKNESS_M / 2.0);
    Ok(Mesh::cuboid(size.into(), 0.05)
        .transformed(&Isometry3::translation(centre.x, centre.y, centre.z)))
}

/// `target-occlusion`: a card in front of one face of the target's main part (the tallest
/// part at least 1 cm across: the lower block, the socket, the nail's block, the board),
/// in the target frame. The face is a side face facing the camera, drawn from `rng`. The
/// card stands [`TARGET_CARD_GAP_M`] in front of it, as wide as the face, from the part's
/// bottom up to the face's top or [`TARGET_CARD_SIGHT_MARGIN_M`] below the lowest sight
/// line from the camera to a target task point through the card, so every target task
/// point stays in sight (edges of the target behind it are hidden, and the truth says so).
/// A flat part (a pad, the cloth) leaves no room for a standing card: a sticker then lies
/// on the part's top along that face, 8 mm clear of every target task point.
pub fn target_card(
    task: &TaskScene,
    world_from_target: &Isometry3<f64>,
    eye_world: &Point3<f64>,
    rng: &mut impl Rng,
) -> Result<Mesh> {
    let all: Vec<Bounds> = task
        .target
        .parts
        .iter()
        .filter_map(|(m, _, _)| Bounds::of(m))
        .collect();
    let wide = |b: &&Bounds| b.size().x >= 0.01 && b.size().y >= 0.01;
    let b = all
        .iter()
        .filter(wide)
        .max_by(|a, c| a.size().z.total_cmp(&c.size().z))
        .or_else(|| all.first())
        .copied()
        .ok_or_else(|| unsupported(task, "target-occlusion: the target has no mesh"))?;
    let eye = (world_from_target.inverse() * eye_world).coords;
    let faces = [(0, -1.0), (0, 1.0), (1, -1.0), (1, 1.0)];
    let (axis, sign) = pick_facing(&faces, &b, &eye, rng)
        .ok_or_else(|| unsupported(task, "target-occlusion: no face"))?;
    let n = unit(axis, sign);
    let lateral = 1 - axis;
    let e = unit(lateral, 1.0);
    let face = n.dot(&b.face_centre(axis, sign));
    let (a0, a1) = (b.lo[lateral], b.hi[lateral]);
    let points: Vec<Vector3<f64>> = task
        .points
        .iter()
        .filter(|p| p.body == Body::Target)
        .flat_map(|p| p.points_m.iter().map(|q| Vector3::from(*q)))
        .collect();
    // The standing card's plane, and its top: below every sight line through it.
    let plane = face + TARGET_CARD_GAP_M;
    let mut top = b.hi.z;
    for p in &points {
        let denom = n.dot(&(p - eye));
        if denom.abs() < 1e-12 {
            continue;
        }
        let t = (plane - n.dot(&eye)) / denom;
        if !(0.0..1.0).contains(&t) {
            continue;
        }
        let q = eye + (p - eye) * t;
        if (a0 - 0.005..=a1 + 0.005).contains(&e.dot(&q)) {
            top = top.min(q.z - TARGET_CARD_SIGHT_MARGIN_M);
        }
    }
    const THICK: f64 = 0.002;
    let mut size = [0.0; 3];
    if top - b.lo.z >= 0.008 {
        size[axis] = THICK;
        size[lateral] = a1 - a0;
        size[2] = top - b.lo.z;
        let c = n * (plane + THICK / 2.0)
            + e * ((a0 + a1) / 2.0)
            + Vector3::z() * ((b.lo.z + top) / 2.0);
        return Ok(Mesh::cuboid(size, 0.08).transformed(&Isometry3::translation(c.x, c.y, c.z)));
    }
    // A sticker on the top along the face, clear of the task points near it.
    let (mid, half) = ((a0 + a1) / 2.0, 0.35 * (a1 - a0));
    let clear = 0.008;
    let nearest = points
        .iter()
        .filter(|p| (e.dot(p) - mid).abs() <= half + clear)
        .map(|p| n.dot(p))
        .fold(f64::NEG_INFINITY, f64::max);
    let depth = (0.5 * b.size()[axis]).min(face - nearest - clear);
    if depth < 0.005 {
        return Err(unsupported(
            task,
            "target-occlusion: no room for a card that leaves the task points in sight",
        ));
    }
    size[axis] = depth;
    size[lateral] = 2.0 * half;
    size[2] = 0.001;
    let c = n * (face - depth / 2.0) + e * mid + Vector3::z() * (b.hi.z + 0.0007);
    Ok(Mesh::cuboid(size, 0.08).transformed(&Isometry3::translation(c.x, c.y, c.z)))
}

/// `extra-object`'s object: its mesh (object frame, standing on z = 0), its pose and its
/// texture.
#[derive(Debug, Clone)]
pub struct ExtraObject {
    /// The mesh, object frame.
    pub mesh: Mesh,
    /// Where it stands.
    pub world_from_object: Isometry3<f64>,
    /// Its texture.
    pub texture: TextureKind,
}

/// `extra-object`: a box or a mug (drawn from `rng`, in one of four colours) standing on the
/// table beside the target, 2–3.5 cm clear of the target's footprint along the world x
/// axis (the side drawn), at the target's depth or up to 4 cm behind it: beside the camera's
/// view of the target, not on the tool's way down onto it.
pub fn extra_object(
    task: &TaskScene,
    world_from_target: &Isometry3<f64>,
    rng: &mut impl Rng,
) -> ExtraObject {
    let t = world_from_target.translation.vector;
    let reach = task
        .target
        .parts
        .iter()
        .flat_map(|(m, _, _)| m.positions.iter())
        .map(|p| {
            let w =
                world_from_target * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            (w.x - t.x).abs()
        })
        .fold(0.0, f64::max);
    let colours = [
        [40, 110, 200],
        [235, 140, 30],
        [80, 165, 70],
        [150, 60, 160],
    ];
    let base = colours[rng.random_range(0..colours.len())];
    let (mesh, radius, texture) = if rng.random_bool(0.5) {
        let size = [
            rng.random_range(0.05..0.08),
            rng.random_range(0.04..0.07),
            rng.random_range(0.04..0.07),
        ];
        let mesh =
            Mesh::cuboid(size, 0.1).transformed(&Isometry3::translation(0.0, 0.0, size[2] / 2.0));
        let texture = TextureKind::PrintedPlastic {
            base,
            ink: [245, 245, 240],
        };
        (mesh, size[0].hypot(size[1]) / 2.0, texture)
    } else {
        let (r, h) = (rng.random_range(0.03..0.038), rng.random_range(0.065..0.08));
        let mut mesh = Mesh::cylinder(r, h, 20, 0.1);
        // A handle: a vertical bar and two arms.
        mesh.append(
            &Mesh::cuboid([0.008, 0.012, 0.55 * h], 0.1),
            &Isometry3::translation(r + 0.012, 0.0, 0.5 * h),
        );
        for z in [0.225 * h, 0.775 * h] {
            mesh.append(
                &Mesh::cuboid([0.016, 0.012, 0.008], 0.1),
                &Isometry3::translation(r + 0.006, 0.0, z),
            );
        }
        (mesh, r + 0.016, TextureKind::Plain { base })
    };
    let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let x = t.x + side * (reach + radius + rng.random_range(0.02..0.035));
    let y = t.y + rng.random_range(-0.01..0.04);
    let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
    ExtraObject {
        mesh,
        world_from_object: Isometry3::from_parts(
            Translation3::new(x, y, 0.0),
            UnitQuaternion::from_scaled_axis(Vector3::z() * yaw),
        ),
        texture,
    }
}

/// `opposite-light`: a lamp on the side of the scene opposite the main (sun) light: the sun
/// shines from the left (and the front, and above), the lamp from the right, at the sun's
/// bearing mirrored across the camera's vertical plane (world x flipped), 0.55 m from the
/// target horizontally and 0.45 m above it, pointing at it with a wide cone. On for the
/// whole trial, it brightens the faces the sun leaves in shade (the right-hand faces, the
/// fronts) and throws a bright pool on the table.
pub fn opposite_lamp(lighting: &Lighting, world_from_target: &Isometry3<f64>) -> Spotlight {
    let d = Vector3::from(lighting.sun_direction_world);
    // The sun travels along `d`, so it shines from `-d`; mirrored in x.
    let h = Vector3::new(d.x, -d.y, 0.0);
    let h = if h.norm() > 1e-9 {
        h.normalize()
    } else {
        Vector3::x()
    };
    let t = world_from_target.translation.vector;
    let p = t + h * 0.55 + Vector3::z() * 0.45;
    let dir = (t - p).normalize();
    Spotlight {
        position_world: p.into(),
        direction_world: dir.into(),
        inner_rad: 0.45,
        outer_rad: 1.1,
        intensity: 0.6,
    }
}

fn unsupported(task: &TaskScene, what: &str) -> Error {
    Error::Unsupported {
        what: format!("{what} ({})", task.name),
    }
}
