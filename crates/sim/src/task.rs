//! The nine tasks: their objects (parametric meshes with procedural textures), the image
//! constraints each declares, the 3D task-relevant parts on tool and target, the goal
//! relation between them and the 3D success condition.
//!
//! Frames: world z up, table top at z = 0. Each task has a *tool* (moved by the hand or the
//! arm) and a *target* (static); task-relevant parts are given in the tool or target frame.
//! A part lists alternatives (e.g. the four corners of the hammer's face): any of them makes
//! a selection correct (the thesis notes several features define the same constraint, 6.5).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::mesh::Mesh;
use crate::texture::{Texture, TextureKind};

/// The tasks of the thesis (Tables 3.1, 5.1, 6.2, 7.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum TaskName {
    /// Put a block on a marked target pad (PP).
    #[cfg_attr(feature = "clap", value(name = "sorting"))]
    Sorting,
    /// Bring a square peg to a hole (PP + LL).
    #[cfg_attr(feature = "clap", value(name = "insertion"))]
    Insertion,
    /// Fold a cloth along its hinge, corner onto corner (PP).
    #[cfg_attr(feature = "clap", value(name = "folding"))]
    Folding,
    /// Bring a screwdriver tip to a screw head (PP).
    #[cfg_attr(feature = "clap", value(name = "screwing"))]
    Screwing,
    /// Bring a hammer's face onto a nail head, head parallel to the nail (PP + LL).
    #[cfg_attr(feature = "clap", value(name = "hammering"))]
    Hammering,
    /// Stack one block on another (PP).
    #[cfg_attr(feature = "clap", value(name = "stack-blocks"))]
    StackBlocks,
    /// Put a plug into a socket on a circuit board (PP, 3 DOF).
    #[cfg_attr(feature = "clap", value(name = "plug-in"))]
    PlugIn,
    /// Plug-in with the plug's edges parallel to the socket's (PP + LL, 6 DOF).
    #[cfg_attr(feature = "clap", value(name = "plug-in-6dof"))]
    // Named as everywhere else (serde's kebab-case would write `plug-in6-dof`, which is
    // still read).
    #[serde(rename = "plug-in-6dof", alias = "plug-in6-dof")]
    PlugIn6Dof,
    /// Chapter 3's screwdriver task: tip on screw, shaft upright (PP + LL).
    #[cfg_attr(feature = "clap", value(name = "screwdriver"))]
    Screwdriver,
}

impl TaskName {
    /// All tasks.
    pub const ALL: [TaskName; 9] = [
        Self::Sorting,
        Self::Insertion,
        Self::Folding,
        Self::Screwing,
        Self::Hammering,
        Self::StackBlocks,
        Self::PlugIn,
        Self::PlugIn6Dof,
        Self::Screwdriver,
    ];

    /// Whether the task has a robot: every task but folding, whose cloth flap is folded by
    /// the demonstrator's hand about its hinge ([`Motion::Hinge`]; no robot videos, no
    /// closed-loop trials).
    pub fn has_robot(self) -> bool {
        !matches!(self, Self::Folding)
    }

    /// The command-line name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Sorting => "sorting",
            Self::Insertion => "insertion",
            Self::Folding => "folding",
            Self::Screwing => "screwing",
            Self::Hammering => "hammering",
            Self::StackBlocks => "stack-blocks",
            Self::PlugIn => "plug-in",
            Self::PlugIn6Dof => "plug-in-6dof",
            Self::Screwdriver => "screwdriver",
        }
    }
}

impl std::fmt::Display for TaskName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The categorical object variant (hammers A–D of Ch. 6; other tasks have variants too:
/// A is the default, B another texture, C other proportions, D B's texture with a shape
/// between A's and C's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ObjectVariant {
    /// Wooden handle, steel head (the default).
    #[cfg_attr(feature = "clap", value(name = "A", alias = "a"))]
    #[default]
    A,
    /// Another texture.
    #[cfg_attr(feature = "clap", value(name = "B", alias = "b"))]
    B,
    /// Other proportions.
    #[cfg_attr(feature = "clap", value(name = "C", alias = "c"))]
    C,
    /// Unseen: B's texture, shape between A and C.
    #[cfg_attr(feature = "clap", value(name = "D", alias = "d"))]
    D,
}

/// Which rigid body a part belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Body {
    /// The moved object.
    Tool,
    /// The static object.
    Target,
}

/// A task-relevant point part: alternatives in its body's frame (the first is primary).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointPart {
    /// Name, e.g. `hammer-face`.
    pub name: String,
    /// Body whose frame the points are in.
    pub body: Body,
    /// Alternatives, metres; the first is the primary one used for errors.
    pub points_m: Vec<[f64; 3]>,
}

/// A task-relevant edge part: alternative segments in its body's frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EdgePart {
    /// Name, e.g. `nail-shaft`.
    pub name: String,
    /// Body whose frame the segments are in.
    pub body: Body,
    /// Alternatives `[start, end]`, metres; the first is primary.
    pub segments_m: Vec<[[f64; 3]; 2]>,
}

/// One image constraint of a task, naming its parts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum ConstraintSpec {
    /// Point-to-point: a tool point onto a target point.
    PointToPoint {
        /// Tool point part.
        tool: String,
        /// Target point part.
        target: String,
    },
    /// Point-to-line: a tool point onto a target edge.
    PointToLine {
        /// Tool point part.
        tool: String,
        /// Target edge part.
        target: String,
    },
    /// Line-to-line parallel: a tool edge parallel to a target edge.
    LineToLine {
        /// Tool edge part.
        tool: String,
        /// Target edge part.
        target: String,
    },
}

impl ConstraintSpec {
    /// The constraint type (PP, PL or LL) of this constraint: the one spec -> kind mapping.
    pub fn kind(&self) -> geotask_geometry::ConstraintKind {
        use geotask_geometry::ConstraintKind;
        match self {
            Self::PointToPoint { .. } => ConstraintKind::PointToPoint,
            Self::PointToLine { .. } => ConstraintKind::PointToLine,
            Self::LineToLine { .. } => ConstraintKind::LineToLine,
        }
    }
}

/// The 3D success condition.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SuccessCondition {
    /// Largest distance between the primary points of every PP constraint, metres.
    pub max_position_error_m: f64,
    /// Largest angle between the tool axis and the target axis, radians.
    pub max_angle_error_rad: f64,
    /// Tool axis, tool frame (unit).
    pub tool_axis: [f64; 3],
    /// Target axis, target frame (unit).
    pub target_axis: [f64; 3],
}

/// How the tool moves between its start and the goal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Motion {
    /// A free rigid motion ending with an approach along world +z.
    Free {
        /// Height of the pre-goal waypoint above the goal, metres.
        approach_m: f64,
    },
    /// A rotation about the target frame's y axis (the cloth's hinge), from 0 to `goal_rad`.
    Hinge {
        /// Fold angle at the goal.
        goal_rad: f64,
    },
}

/// How the demonstrator's hand holds the tool.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Grip {
    /// A fist around a handle along the grasp frame's x axis.
    Fist,
    /// Thumb and finger from above (grasp frame z up), pinching along y.
    Pinch,
}

/// A drawable object: meshes in its body frame, each with a texture index into the task's bank.
#[derive(Debug, Clone, Default)]
pub struct Object {
    /// `(mesh, texture index, double sided)`.
    pub parts: Vec<(Mesh, usize, bool)>,
}

impl Object {
    fn add(&mut self, mesh: Mesh, texture: usize, pose: Isometry3<f64>) {
        self.parts.push((mesh.transformed(&pose), texture, false));
    }
}

/// A task fully instantiated: objects, textures, parts, constraints, goal and success.
#[derive(Debug, Clone)]
pub struct TaskScene {
    /// Which task.
    pub name: TaskName,
    /// Which object variant.
    pub variant: ObjectVariant,
    /// Texture bank indexed by the objects.
    pub textures: Vec<Texture>,
    /// The moved object.
    pub tool: Object,
    /// The static object.
    pub target: Object,
    /// Nominal pose of the target.
    pub world_from_target: Isometry3<f64>,
    /// The goal pose of the tool relative to the target.
    pub target_from_tool_goal: Isometry3<f64>,
    /// The grasp frame in the tool frame (where the hand or gripper holds it).
    pub tool_from_grasp: Isometry3<f64>,
    /// The demonstrator's grip.
    pub grip: Grip,
    /// Point parts.
    pub points: Vec<PointPart>,
    /// Edge parts.
    pub edges: Vec<EdgePart>,
    /// The constraints (the task is their conjunction, section 2.2.3).
    pub constraints: Vec<ConstraintSpec>,
    /// 3D success.
    pub success: SuccessCondition,
    /// How the tool moves.
    pub motion: Motion,
}

/// Texture bank builder: each texture gets its own seed derived from the task seed.
struct Bank {
    seed: u64,
    textures: Vec<Texture>,
}

impl Bank {
    fn add(&mut self, kind: TextureKind) -> usize {
        let s = self.seed.wrapping_add(self.textures.len() as u64 * 7919);
        self.textures.push(Texture::generate(kind, s));
        self.textures.len() - 1
    }
}

fn iso(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::translation(x, y, z)
}

fn rot(axis: Vector3<f64>, angle: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(axis * angle)
}

fn corners(half_x: f64, half_y: f64, z: f64) -> Vec<[f64; 3]> {
    vec![
        [half_x, -half_y, z],
        [-half_x, -half_y, z],
        [half_x, half_y, z],
        [-half_x, half_y, z],
    ]
}

fn vertical_edges(half_x: f64, half_y: f64, z0: f64, z1: f64) -> Vec<[[f64; 3]; 2]> {
    corners(half_x, half_y, 0.0)
        .into_iter()
        .map(|c| [[c[0], c[1], z0], [c[0], c[1], z1]])
        .collect()
}

const WOOD_LIGHT: [u8; 3] = [206, 164, 112];
const WOOD_DARK: [u8; 3] = [128, 84, 48];
const STEEL: [u8; 3] = [168, 172, 178];

fn point(name: &str, body: Body, points_m: Vec<[f64; 3]>) -> PointPart {
    PointPart {
        name: name.into(),
        body,
        points_m,
    }
}

fn edge(name: &str, body: Body, segments_m: Vec<[[f64; 3]; 2]>) -> EdgePart {
    EdgePart {
        name: name.into(),
        body,
        segments_m,
    }
}

fn pp(tool: &str, target: &str) -> ConstraintSpec {
    ConstraintSpec::PointToPoint {
        tool: tool.into(),
        target: target.into(),
    }
}

fn ll(tool: &str, target: &str) -> ConstraintSpec {
    ConstraintSpec::LineToLine {
        tool: tool.into(),
        target: target.into(),
    }
}

/// Upright success: positions within 1 cm, tool z within `angle` of target z.
fn upright(angle_rad: f64) -> SuccessCondition {
    SuccessCondition {
        max_position_error_m: 0.01,
        max_angle_error_rad: angle_rad,
        tool_axis: [0.0, 0.0, 1.0],
        target_axis: [0.0, 0.0, 1.0],
    }
}

impl TaskScene {
    /// Builds a task's scene for an object variant; `seed` seeds its textures.
    pub fn new(name: TaskName, variant: ObjectVariant, seed: u64) -> Result<Self> {
        let mut bank = Bank {
            seed,
            textures: Vec::new(),
        };
        let mut tool = Object::default();
        let mut target = Object::default();
        let b = Body::Tool;
        let t = Body::Target;
        let yaw_goal = rot(Vector3::z(), -0.45);
        let scene = match name {
            TaskName::Hammering => {
                // Proportions (head width, head height, handle length, handle thickness).
                let (hw, hh, hl, ht) = match variant {
                    ObjectVariant::A | ObjectVariant::B => (0.030, 0.105, 0.30, 0.026),
                    ObjectVariant::C => (0.040, 0.140, 0.36, 0.032),
                    ObjectVariant::D => (0.035, 0.122, 0.33, 0.029),
                };
                let (handle_tex, head_tex) = match variant {
                    ObjectVariant::A | ObjectVariant::C => (
                        bank.add(TextureKind::Wood {
                            light: WOOD_LIGHT,
                            dark: WOOD_DARK,
                        }),
                        bank.add(TextureKind::BrushedMetal { base: STEEL }),
                    ),
                    ObjectVariant::B | ObjectVariant::D => (
                        bank.add(TextureKind::PrintedPlastic {
                            base: [222, 180, 30],
                            ink: [25, 25, 25],
                        }),
                        // Brass: a dark steel head was the grey of the poster and the
                        // floor behind it on the features' grey frames (DECISIONS §40).
                        bank.add(TextureKind::BrushedMetal {
                            base: [186, 150, 88],
                        }),
                    ),
                };
                // Tool frame: centre of the striking face, head axis +z, handle along +x.
                tool.add(
                    Mesh::cuboid([hw, hw, hh], 0.1),
                    head_tex,
                    iso(0.0, 0.0, hh / 2.0),
                );
                tool.add(
                    Mesh::cuboid([hl, ht, ht * 0.8], 0.25),
                    handle_tex,
                    iso(hw / 2.0 + hl / 2.0, 0.0, hh * 0.55),
                );
                // Target: a wooden block with a nail; target frame at the nail head's top.
                let block = bank.add(TextureKind::Wood {
                    light: [190, 150, 100],
                    dark: [150, 104, 62],
                });
                let nail = bank.add(TextureKind::BrushedMetal {
                    base: [150, 150, 156],
                });
                let (protrude, head_r, head_t) = (0.065, 0.009, 0.004);
                target.add(
                    Mesh::cuboid([0.14, 0.09, 0.05], 0.2),
                    block,
                    iso(0.0, 0.0, -protrude - head_t - 0.025),
                );
                target.add(
                    Mesh::cylinder(0.0032, protrude, 10, 0.05),
                    nail,
                    iso(0.0, 0.0, -protrude - head_t),
                );
                target.add(
                    Mesh::cylinder(head_r, head_t, 16, 0.05),
                    nail,
                    iso(0.0, 0.0, -head_t),
                );
                let h = hw / 2.0;
                let mut face = vec![[0.0, 0.0, 0.0]];
                face.extend(corners(h, h, 0.0));
                Partial {
                    world_from_target: iso(0.0, 0.06, 0.05 + protrude + head_t),
                    target_from_tool_goal: Isometry3::from_parts(
                        Translation3::new(0.0, 0.0, 0.003),
                        yaw_goal,
                    ),
                    tool_from_grasp: iso(hw / 2.0 + hl * 0.78, 0.0, hh * 0.55),
                    grip: Grip::Fist,
                    points: vec![
                        point("hammer-face", b, face),
                        point("nail-head", t, vec![[0.0, 0.0, 0.0]]),
                    ],
                    edges: vec![
                        edge("hammer-head-edge", b, vertical_edges(h, h, 0.0, hh)),
                        edge(
                            "nail-shaft",
                            t,
                            vec![[[0.0, 0.0, -protrude - head_t], [0.0, 0.0, 0.0]]],
                        ),
                    ],
                    constraints: vec![
                        pp("hammer-face", "nail-head"),
                        ll("hammer-head-edge", "nail-shaft"),
                    ],
                    success: upright(0.1),
                    motion: Motion::Free { approach_m: 0.07 },
                }
            }
            TaskName::Sorting | TaskName::StackBlocks => {
                let size = match variant {
                    ObjectVariant::A | ObjectVariant::B => 0.045,
                    ObjectVariant::C => 0.055,
                    ObjectVariant::D => 0.05,
                };
                let (base, ink) = match variant {
                    ObjectVariant::A | ObjectVariant::C => ([200, 50, 40], [245, 240, 230]),
                    _ => ([40, 90, 190], [250, 220, 40]),
                };
                let block = bank.add(TextureKind::PrintedPlastic { base, ink });
                tool.add(
                    Mesh::cuboid([size; 3], 0.09),
                    block,
                    iso(0.0, 0.0, size / 2.0),
                );
                let h = size / 2.0;
                let (target_z, target_part) = if name == TaskName::Sorting {
                    let pad = bank.add(TextureKind::Cardboard);
                    let ink = bank.add(TextureKind::Plain { base: [30, 30, 36] });
                    target.add(
                        Mesh::cuboid([0.13, 0.13, 0.006], 0.3),
                        pad,
                        iso(0.0, 0.0, -0.0035),
                    );
                    target.add(
                        Mesh::cuboid([size, size, 0.001], 0.1),
                        ink,
                        iso(0.0, 0.0, -0.0005),
                    );
                    (0.006, "pad-marker-corner")
                } else {
                    let other = bank.add(TextureKind::PrintedPlastic {
                        base: [230, 200, 60],
                        ink: [40, 40, 120],
                    });
                    target.add(
                        Mesh::cuboid([0.055; 3], 0.09),
                        other,
                        iso(0.0, 0.0, -0.0275),
                    );
                    (0.055, "block-top-corner")
                };
                let th = if name == TaskName::Sorting { h } else { 0.0275 };
                let tool_part = "block-bottom-corner";
                Partial {
                    world_from_target: Isometry3::from_parts(
                        Translation3::new(0.02, 0.06, target_z),
                        rot(Vector3::z(), 0.3),
                    ),
                    target_from_tool_goal: iso(0.0, 0.0, 0.002),
                    tool_from_grasp: iso(0.0, 0.0, size),
                    grip: Grip::Pinch,
                    points: vec![
                        point(tool_part, b, corners(h, h, 0.0)),
                        point(target_part, t, corners(th.min(h), th.min(h), 0.0)),
                    ],
                    edges: vec![],
                    constraints: vec![pp(tool_part, target_part)],
                    success: SuccessCondition {
                        max_angle_error_rad: 0.35,
                        ..upright(0.35)
                    },
                    motion: Motion::Free { approach_m: 0.06 },
                }
            }
            TaskName::Insertion => {
                let peg = bank.add(TextureKind::PrintedPlastic {
                    base: [60, 150, 80],
                    ink: [240, 240, 240],
                });
                // A painted board: its vertical edges are the LL target.
                let board = bank.add(TextureKind::Plain {
                    base: [214, 206, 186],
                });
                let hole = bank.add(TextureKind::Plain { base: [18, 16, 14] });
                let (pw, pl) = (0.02, 0.11);
                tool.add(
                    Mesh::cuboid([pw, pw, pl], 0.1),
                    peg,
                    iso(0.0, 0.0, pl / 2.0),
                );
                target.add(
                    Mesh::cuboid([0.16, 0.10, 0.045], 0.2),
                    board,
                    iso(0.0, 0.0, -0.0225),
                );
                target.add(
                    // As wide as the peg: at the goal each peg-tip corner lies on the matching
                    // hole corner, so the PP constraint's zero is the goal (a wider hole put
                    // it 1.5 cm away along the camera ray: docs/UVS.md).
                    Mesh::cuboid([0.020, 0.020, 0.001], 0.1),
                    hole,
                    iso(0.0, 0.0, 0.0003),
                );
                Partial {
                    world_from_target: iso(0.0, 0.07, 0.045),
                    target_from_tool_goal: iso(0.0, 0.0, 0.002),
                    tool_from_grasp: iso(0.0, 0.0, pl * 0.8),
                    grip: Grip::Pinch,
                    points: vec![
                        point("peg-tip-corner", b, corners(pw / 2.0, pw / 2.0, 0.0)),
                        point("hole-corner", t, corners(0.010, 0.010, 0.001)),
                    ],
                    edges: vec![
                        edge("peg-edge", b, vertical_edges(pw / 2.0, pw / 2.0, 0.0, pl)),
                        edge("board-edge", t, vertical_edges(0.08, 0.05, -0.045, 0.0)),
                    ],
                    constraints: vec![
                        pp("peg-tip-corner", "hole-corner"),
                        ll("peg-edge", "board-edge"),
                    ],
                    success: upright(0.1),
                    motion: Motion::Free { approach_m: 0.06 },
                }
            }
            TaskName::Screwing | TaskName::Screwdriver => {
                let handle = bank.add(TextureKind::Plain {
                    base: [200, 40, 30],
                });
                let metal = bank.add(TextureKind::Plain {
                    base: [170, 172, 176],
                });
                let block = bank.add(TextureKind::Plain {
                    base: [214, 206, 186],
                });
                let (shaft_l, handle_l) = (0.09, 0.10);
                tool.add(
                    Mesh::frustum(0.0015, 0.0035, 0.008, 10, 0.05),
                    metal,
                    Isometry3::identity(),
                );
                tool.add(
                    Mesh::cylinder(0.0035, shaft_l, 10, 0.05),
                    metal,
                    iso(0.0, 0.0, 0.008),
                );
                tool.add(
                    Mesh::cylinder(0.014, handle_l, 14, 0.08),
                    handle,
                    iso(0.0, 0.0, 0.008 + shaft_l),
                );
                target.add(
                    Mesh::cuboid([0.12, 0.09, 0.04], 0.2),
                    block,
                    iso(0.0, 0.0, -0.022),
                );
                target.add(
                    Mesh::cylinder(0.009, 0.002, 16, 0.05),
                    metal,
                    iso(0.0, 0.0, -0.002),
                );
                let top = 0.008 + shaft_l + handle_l;
                let mut parts = Partial {
                    world_from_target: iso(0.0, 0.06, 0.042),
                    target_from_tool_goal: iso(0.0, 0.0, 0.001),
                    tool_from_grasp: Isometry3::from_parts(
                        Translation3::new(0.0, 0.0, top - 0.04),
                        rot(Vector3::y(), -std::f64::consts::FRAC_PI_2),
                    ),
                    grip: Grip::Fist,
                    points: vec![
                        point("screwdriver-tip", b, vec![[0.0, 0.0, 0.0]]),
                        point("screw-head", t, vec![[0.0, 0.0, 0.0]]),
                    ],
                    edges: vec![],
                    constraints: vec![pp("screwdriver-tip", "screw-head")],
                    success: upright(0.26),
                    motion: Motion::Free { approach_m: 0.05 },
                };
                if name == TaskName::Screwdriver {
                    // Chapter 3's task also needs the shaft upright: LL against the block's
                    // vertical edges.
                    parts.edges = vec![
                        edge(
                            "screwdriver-shaft",
                            b,
                            vec![[[0.0, 0.0, 0.0], [0.0, 0.0, 0.008 + shaft_l]]],
                        ),
                        edge("block-edge", t, vertical_edges(0.06, 0.045, -0.042, -0.002)),
                    ];
                    parts
                        .constraints
                        .push(ll("screwdriver-shaft", "block-edge"));
                    parts.success = upright(0.1);
                }
                parts
            }
            TaskName::PlugIn | TaskName::PlugIn6Dof => {
                let board = bank.add(TextureKind::CircuitBoard);
                let socket = bank.add(TextureKind::Plain {
                    base: [235, 235, 228],
                });
                let hole = bank.add(TextureKind::Plain { base: [20, 20, 22] });
                let plug = bank.add(TextureKind::PrintedPlastic {
                    base: [30, 30, 34],
                    ink: [230, 230, 230],
                });
                target.add(
                    Mesh::cuboid([0.18, 0.13, 0.006], 0.2),
                    board,
                    iso(0.0, 0.0, -0.04 - 0.003),
                );
                target.add(
                    Mesh::cuboid([0.036, 0.02, 0.04], 0.1),
                    socket,
                    iso(0.0, 0.0, -0.02),
                );
                target.add(
                    Mesh::cuboid([0.026, 0.01, 0.001], 0.1),
                    hole,
                    iso(0.0, 0.0, 0.0003),
                );
                tool.add(
                    Mesh::cuboid([0.026, 0.010, 0.045], 0.1),
                    plug,
                    iso(0.0, 0.0, 0.0225),
                );
                tool.add(
                    Mesh::cylinder(0.003, 0.08, 8, 0.05),
                    hole,
                    iso(0.0, 0.0, 0.045),
                );
                let mut parts = Partial {
                    world_from_target: Isometry3::from_parts(
                        Translation3::new(0.0, 0.06, 0.046),
                        rot(Vector3::z(), 0.2),
                    ),
                    target_from_tool_goal: iso(0.0, 0.0, 0.001),
                    tool_from_grasp: iso(0.0, 0.0, 0.03),
                    grip: Grip::Pinch,
                    points: vec![
                        point("plug-tip-corner", b, corners(0.013, 0.005, 0.0)),
                        point("socket-corner", t, corners(0.013, 0.005, 0.001)),
                    ],
                    edges: vec![],
                    constraints: vec![pp("plug-tip-corner", "socket-corner")],
                    success: SuccessCondition {
                        max_angle_error_rad: 0.5,
                        ..upright(0.5)
                    },
                    motion: Motion::Free { approach_m: 0.05 },
                };
                if name == TaskName::PlugIn6Dof {
                    parts.edges = vec![
                        edge("plug-edge", b, vertical_edges(0.013, 0.005, 0.0, 0.045)),
                        edge("socket-edge", t, vertical_edges(0.018, 0.01, -0.04, 0.0)),
                    ];
                    parts.constraints.push(ll("plug-edge", "socket-edge"));
                    parts.success = upright(0.1);
                }
                parts
            }
            TaskName::Folding => {
                let (base, seamless) = match variant {
                    ObjectVariant::A | ObjectVariant::C => ([215, 190, 70], 0),
                    _ => ([225, 130, 150], 1),
                };
                let _ = seamless;
                let cloth = bank.add(TextureKind::Fabric { base });
                let (half_w, half_d) = (0.12, 0.08);
                // Target frame on the hinge line; the fixed half extends to -x, the flap (tool) to +x.
                let fixed = Mesh::grid(half_w, 2.0 * half_d, 6, 8, 0.15);
                target.parts.push((
                    fixed.transformed(&iso(-half_w / 2.0, 0.0, 0.0)),
                    cloth,
                    true,
                ));
                tool.parts
                    .push((fixed.transformed(&iso(half_w / 2.0, 0.0, 0.0)), cloth, true));
                Partial {
                    world_from_target: Isometry3::from_parts(
                        Translation3::new(0.0, 0.05, 0.001),
                        rot(Vector3::z(), 0.15),
                    ),
                    target_from_tool_goal: Isometry3::from_parts(
                        Translation3::new(0.0, 0.0, 0.004),
                        rot(Vector3::y(), -std::f64::consts::PI),
                    ),
                    tool_from_grasp: iso(half_w, half_d, 0.0),
                    grip: Grip::Pinch,
                    points: vec![
                        point(
                            "flap-corner",
                            b,
                            vec![[half_w, half_d, 0.0], [half_w, -half_d, 0.0]],
                        ),
                        point(
                            "cloth-corner",
                            t,
                            vec![[-half_w, half_d, 0.0], [-half_w, -half_d, 0.0]],
                        ),
                    ],
                    edges: vec![],
                    constraints: vec![pp("flap-corner", "cloth-corner")],
                    success: SuccessCondition {
                        max_position_error_m: 0.02,
                        max_angle_error_rad: 0.3,
                        tool_axis: [0.0, 0.0, -1.0],
                        target_axis: [0.0, 0.0, 1.0],
                    },
                    motion: Motion::Hinge {
                        goal_rad: std::f64::consts::PI,
                    },
                }
            }
        };
        Ok(Self {
            name,
            variant,
            textures: bank.textures,
            tool,
            target,
            world_from_target: scene.world_from_target,
            target_from_tool_goal: scene.target_from_tool_goal,
            tool_from_grasp: scene.tool_from_grasp,
            grip: scene.grip,
            points: scene.points,
            edges: scene.edges,
            constraints: scene.constraints,
            success: scene.success,
            motion: scene.motion,
        })
    }

    /// The tool's goal pose for a target pose.
    pub fn goal_pose(&self, world_from_target: &Isometry3<f64>) -> Isometry3<f64> {
        world_from_target * self.target_from_tool_goal
    }

    /// Tool pose for a hinge angle (folding), relative to the world.
    pub fn hinge_pose(
        world_from_target: &Isometry3<f64>,
        angle_rad: f64,
        lift_m: f64,
    ) -> Isometry3<f64> {
        world_from_target
            * Isometry3::from_parts(
                Translation3::new(0.0, 0.0, lift_m),
                rot(Vector3::y(), -angle_rad),
            )
    }

    /// Looks up a point part by name.
    pub fn point_part(&self, name: &str) -> Option<&PointPart> {
        self.points.iter().find(|p| p.name == name)
    }

    /// Looks up an edge part by name.
    pub fn edge_part(&self, name: &str) -> Option<&EdgePart> {
        self.edges.iter().find(|p| p.name == name)
    }

    /// The 3D task errors for tool and target poses: the largest primary-point distance over
    /// PP/PL constraints (metres) and the tool/target axis angle (radians).
    pub fn task_error(
        &self,
        world_from_tool: &Isometry3<f64>,
        world_from_target: &Isometry3<f64>,
    ) -> (f64, f64) {
        let pose = |body: Body| {
            if body == Body::Tool {
                world_from_tool
            } else {
                world_from_target
            }
        };
        let mut pos: f64 = 0.0;
        for c in &self.constraints {
            match c {
                ConstraintSpec::PointToPoint { tool, target } => {
                    if let (Some(a), Some(b)) = (self.point_part(tool), self.point_part(target))
                        && let (Some(pa), Some(pb)) = (a.points_m.first(), b.points_m.first())
                    {
                        let wa = pose(a.body) * Point3::from(*pa);
                        let wb = pose(b.body) * Point3::from(*pb);
                        pos = pos.max((wa - wb).norm());
                    }
                }
                ConstraintSpec::PointToLine { tool, target } => {
                    if let (Some(a), Some(e)) = (self.point_part(tool), self.edge_part(target))
                        && let (Some(pa), Some(s)) = (a.points_m.first(), e.segments_m.first())
                    {
                        let p = pose(a.body) * Point3::from(*pa);
                        let (s0, s1) = (
                            pose(e.body) * Point3::from(s[0]),
                            pose(e.body) * Point3::from(s[1]),
                        );
                        let d = (s1 - s0).normalize();
                        let r = p - s0;
                        pos = pos.max((r - d * r.dot(&d)).norm());
                    }
                }
                ConstraintSpec::LineToLine { .. } => {}
            }
        }
        let ta = world_from_tool.rotation * Vector3::from(self.success.tool_axis);
        let tb = world_from_target.rotation * Vector3::from(self.success.target_axis);
        let angle = ta.normalize().dot(&tb.normalize()).clamp(-1.0, 1.0).acos();
        (pos, angle)
    }

    /// Whether the 3D success condition holds.
    pub fn is_success(
        &self,
        world_from_tool: &Isometry3<f64>,
        world_from_target: &Isometry3<f64>,
    ) -> bool {
        let (p, a) = self.task_error(world_from_tool, world_from_target);
        p <= self.success.max_position_error_m && a <= self.success.max_angle_error_rad
    }
}

struct Partial {
    world_from_target: Isometry3<f64>,
    target_from_tool_goal: Isometry3<f64>,
    tool_from_grasp: Isometry3<f64>,
    grip: Grip,
    points: Vec<PointPart>,
    edges: Vec<EdgePart>,
    constraints: Vec<ConstraintSpec>,
    success: SuccessCondition,
    motion: Motion,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spec_names_its_constraint_kind() {
        use geotask_geometry::ConstraintKind;
        let (tool, target) = (String::from("a"), String::from("b"));
        let pp = ConstraintSpec::PointToPoint {
            tool: tool.clone(),
            target: target.clone(),
        };
        let pl = ConstraintSpec::PointToLine {
            tool: tool.clone(),
            target: target.clone(),
        };
        let ll = ConstraintSpec::LineToLine { tool, target };
        assert_eq!(pp.kind(), ConstraintKind::PointToPoint);
        assert_eq!(pl.kind(), ConstraintKind::PointToLine);
        assert_eq!(ll.kind(), ConstraintKind::LineToLine);
        // Insertion declares PP then LL (its two Table 5.1 rows).
        let kinds = |name| {
            TaskScene::new(name, ObjectVariant::A, 0)
                .unwrap()
                .constraints
                .iter()
                .map(ConstraintSpec::kind)
                .collect::<Vec<_>>()
        };
        assert_eq!(
            kinds(TaskName::Insertion),
            [ConstraintKind::PointToPoint, ConstraintKind::LineToLine]
        );
    }

    #[test]
    fn every_task_builds_and_names_round_trip() {
        for name in TaskName::ALL {
            #[cfg(feature = "clap")]
            assert_eq!(
                <TaskName as clap::ValueEnum>::from_str(name.as_str(), false),
                Ok(name),
                "the command-line name is as_str"
            );
            assert_eq!(
                serde_json::to_value(name)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_owned)),
                Some(name.as_str().to_owned()),
                "the file name is as_str"
            );
            let s = TaskScene::new(name, ObjectVariant::A, 1).unwrap();
            for c in &s.constraints {
                let (tool, target, line) = match c {
                    ConstraintSpec::PointToPoint { tool, target } => (tool, target, false),
                    ConstraintSpec::PointToLine { tool, target } => (tool, target, true),
                    ConstraintSpec::LineToLine { tool, target } => (tool, target, true),
                };
                assert!(
                    s.point_part(tool).is_some() || s.edge_part(tool).is_some(),
                    "{name}: {tool}"
                );
                if line {
                    assert!(s.edge_part(target).is_some(), "{name}: {target}");
                } else {
                    assert!(s.point_part(target).is_some(), "{name}: {target}");
                }
            }
        }
        #[cfg(feature = "clap")]
        assert!(<TaskName as clap::ValueEnum>::from_str("juggling", false).is_err());
    }

    #[test]
    fn success_holds_at_goal_for_every_task_and_variant() {
        for name in TaskName::ALL {
            for v in [ObjectVariant::A, ObjectVariant::D] {
                let s = TaskScene::new(name, v, 3).unwrap();
                let goal = match s.motion {
                    Motion::Free { .. } => s.goal_pose(&s.world_from_target),
                    Motion::Hinge { goal_rad } => {
                        TaskScene::hinge_pose(&s.world_from_target, goal_rad, 0.004)
                    }
                };
                assert_eq!(
                    name.has_robot(),
                    matches!(s.motion, Motion::Free { .. }),
                    "{name}: a robot task is exactly a free-motion task"
                );
                assert!(
                    s.is_success(&goal, &s.world_from_target),
                    "{name} {v:?} at goal: {:?}",
                    s.task_error(&goal, &s.world_from_target)
                );
            }
        }
    }
}
