//! The rendered world: a task scene on a table before a wall, background clutter and
//! distractors, the camera and lights, the demonstrator's hand or the Gen3 holding the tool,
//! the variations of Tables 3.2 / 5.2 (named in `variation`, whose `scene` builds what
//! Table 3.2's add), and the per-frame ground truth.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, Intrinsics};
use crate::error::{Error, Result, invalid};
use crate::mesh::Mesh;
use crate::raster::{DrawItem, Lighting, RenderSettings, Renderer, RgbFrame, Spotlight};
use crate::task::{Body, ConstraintSpec, Grip, ObjectVariant, TaskName, TaskScene};
use crate::texture::{Texture, TextureKind};
use crate::truth::{
    ConstraintTruth, FrameTruth, PointTruth, PoseTruth, SegmentTruth, TRUTH_SCHEMA_VERSION,
};
use crate::variation::scene;

pub use crate::variation::Variation;

/// Settings of a world; [`WorldConfig::new`] documents the defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldConfig {
    /// The task.
    pub task: TaskName,
    /// The object variant (default A).
    pub variant: ObjectVariant,
    /// Camera intrinsics (default: the Xtion, 640x480, f = 525).
    pub intrinsics: Intrinsics,
    /// Variation, if any (default none).
    pub variation: Option<Variation>,
    /// Background clutter: 0 plain wall, 1 (default) clutter wall and two distractors, 2 five distractors.
    pub clutter: u8,
    /// Sensor noise, digital numbers (default 2.0).
    pub noise_sigma_dn: f64,
    /// Seed of every random choice of the world (textures, variation, distractors).
    pub seed: u64,
}

impl WorldConfig {
    /// Defaults for a task: variant A, 640x480 Xtion, no variation, clutter 1, noise 2 DN, seed 0.
    pub fn new(task: TaskName) -> Self {
        Self {
            task,
            variant: ObjectVariant::A,
            intrinsics: Intrinsics::default(),
            variation: None,
            clutter: 1,
            noise_sigma_dn: 2.0,
            seed: 0,
        }
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        self.intrinsics.validate()?;
        if self.clutter > 2 {
            return Err(invalid("clutter", format!("{} not in 0..=2", self.clutter)));
        }
        if !(self.noise_sigma_dn.is_finite() && (0.0..=64.0).contains(&self.noise_sigma_dn)) {
            return Err(invalid("noise_sigma_dn", "must be within [0, 64]"));
        }
        Ok(())
    }
}

/// Who holds the tool in a frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Holder {
    /// Nobody (the tool floats; used by tests and `render`).
    None,
    /// The demonstrator's hand.
    Hand,
    /// The Gen3 at joint positions `q` (radians).
    Robot(Vec<f64>),
}

/// The dynamic state of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameState {
    /// Frame number.
    pub frame_index: u32,
    /// Time, seconds.
    pub time_secs: f64,
    /// Tool pose.
    pub world_from_tool: Isometry3<f64>,
    /// Who holds it.
    pub holder: Holder,
    /// Occluder pose (occlusion variation), if present in this frame.
    pub world_from_occluder: Option<Isometry3<f64>>,
    /// Whether the variation's spotlight is on.
    pub spotlight_on: bool,
}

struct Drawable {
    mesh: Mesh,
    texture: usize,
    double_sided: bool,
    world_from_object: Isometry3<f64>,
}

/// The Gen3 as drawn: chain, visual model, meshes per placed shape.
pub struct RobotRig {
    /// The arm (with the tool frame as effector).
    pub arm: geotask_kinova::Gen3,
    /// Pose of the arm's base in the world.
    pub world_from_base: Isometry3<f64>,
    /// Effector (Gen3 `EndEffector_Link`) to tool, including the grasp offset.
    pub effector_from_tool: Isometry3<f64>,
    link_textures: Vec<usize>,
    gripper: Mesh,
}

impl std::fmt::Debug for RobotRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotRig")
            .field("world_from_base", &self.world_from_base)
            .finish_non_exhaustive()
    }
}

/// Ground truth: a point is visible unless the rendered surface all around it is more than
/// this far in front of it (metres; see `Renderer::is_visible`).
const VISIBILITY_TOLERANCE_M: f64 = 0.006;

/// A world ready to render frames.
pub struct World {
    /// The settings it was built with.
    pub config: WorldConfig,
    /// The task scene (objects, parts, constraints, success).
    pub task: TaskScene,
    /// The camera (moved by `move-camera`).
    pub camera: Camera,
    /// The lighting without the `illumination` variation's spotlight (with the
    /// `opposite-light` variation's lamp, on for the whole trial).
    pub lighting: Lighting,
    /// The target's pose (randomised by `random-target`, moved by `change-target-*`).
    pub world_from_target: Isometry3<f64>,
    textures: Vec<Texture>,
    statics: Vec<Drawable>,
    /// Drawn with the tool (`tool-occlusion`'s card); poses are in the tool frame.
    tool_extras: Vec<Drawable>,
    hand: [Mesh; 2],
    forearm: Mesh,
    occluder: Mesh,
    skin: usize,
    occluder_texture: usize,
    renderer: Renderer,
    robot: Option<RobotRig>,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("config", &self.config)
            .field("camera", &self.camera)
            .finish_non_exhaustive()
    }
}

/// Nominal camera: in front of and above the table, looking at the workspace.
pub const CAMERA_EYE_M: [f64; 3] = [0.0, -0.44, 0.40];
/// Nominal look-at point.
pub const CAMERA_TARGET_M: [f64; 3] = [0.0, 0.07, 0.15];

fn look_rotation(dir: Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::z(), &dir).unwrap_or_else(UnitQuaternion::identity)
}

impl World {
    /// Builds the world (textures, meshes, camera, lights, variation draws) from its config.
    pub fn new(config: WorldConfig) -> Result<Self> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x5749_4f52_4c44);
        let task = TaskScene::new(
            config.task,
            config.variant,
            config.seed.wrapping_mul(31).wrapping_add(7),
        )?;
        let mut textures = task.textures.clone();
        let mut add = |t: Texture| {
            textures.push(t);
            textures.len() - 1
        };
        let seed = config.seed;
        let messy = config.variation == Some(Variation::BackgroundMessy);
        let table = add(Texture::generate(
            if messy {
                TextureKind::Messy
            } else {
                TextureKind::Fabric { base: [58, 66, 62] }
            },
            seed ^ 1,
        ));
        let wall = add(Texture::generate(
            if messy {
                TextureKind::Messy
            } else if config.clutter == 0 {
                TextureKind::Wall
            } else {
                TextureKind::Clutter
            },
            seed ^ 2,
        ));
        let skin = add(Texture::generate(TextureKind::Skin, seed ^ 3));
        let occluder_texture = add(Texture::generate(TextureKind::Cardboard, seed ^ 4));
        let mut statics = vec![
            Drawable {
                mesh: Mesh::grid(2.4, 1.6, 12, 8, 0.5),
                texture: table,
                double_sided: false,
                world_from_object: Isometry3::translation(0.0, 0.1, 0.0),
            },
            Drawable {
                mesh: Mesh::grid(2.4, 1.4, 12, 7, 0.7),
                texture: wall,
                double_sided: false,
                world_from_object: Isometry3::from_parts(
                    Translation3::new(0.0, 0.9, 0.7),
                    UnitQuaternion::from_scaled_axis(Vector3::x() * std::f64::consts::FRAC_PI_2),
                ),
            },
        ];
        // Distractors: boxes and boards on the table, away from the task's workspace.
        let n_distractors = match config.clutter {
            0 => 0,
            1 => 2,
            _ => 5,
        };
        let kinds = [
            TextureKind::Cardboard,
            TextureKind::CircuitBoard,
            TextureKind::PrintedPlastic {
                base: [240, 240, 235],
                ink: [30, 60, 160],
            },
            TextureKind::Clutter,
        ];
        for i in 0..n_distractors {
            let tex = add(Texture::generate(
                kinds[i % kinds.len()],
                seed ^ (10 + i as u64),
            ));
            let side = if i % 2 == 0 { -1.0 } else { 1.0 };
            let x = side * rng.random_range(0.25..0.42);
            let y = rng.random_range(-0.05..0.35);
            let size = [
                rng.random_range(0.05..0.14),
                rng.random_range(0.05..0.12),
                rng.random_range(0.02..0.12),
            ];
            statics.push(Drawable {
                mesh: Mesh::cuboid(size, 0.15),
                texture: tex,
                double_sided: false,
                world_from_object: Isometry3::from_parts(
                    Translation3::new(x, y, size[2] / 2.0),
                    UnitQuaternion::from_scaled_axis(Vector3::z() * rng.random_range(-0.6..0.6)),
                ),
            });
        }
        let mut world_from_target = task.world_from_target;
        // Table 3.2's variations draw from their own stream, so the older ones keep theirs.
        let mut vrng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x5441_4232_3332);
        let mut eye = Point3::from(CAMERA_EYE_M);
        let mut look = Point3::from(CAMERA_TARGET_M);
        match config.variation {
            Some(Variation::RandomTarget) => {
                let t = world_from_target.translation.vector;
                world_from_target = Isometry3::from_parts(
                    Translation3::new(
                        t.x + rng.random_range(-0.10..0.10),
                        t.y + rng.random_range(-0.06..0.06),
                        t.z,
                    ),
                    UnitQuaternion::from_scaled_axis(Vector3::z() * rng.random_range(-0.6..0.6))
                        * world_from_target.rotation,
                );
            }
            Some(Variation::MoveCamera) => {
                eye += Vector3::new(
                    rng.random_range(-0.15..0.15),
                    rng.random_range(-0.08..0.08),
                    rng.random_range(-0.10..0.10),
                );
                look += Vector3::new(
                    rng.random_range(-0.04..0.04),
                    rng.random_range(-0.04..0.04),
                    rng.random_range(-0.03..0.03),
                );
            }
            Some(v @ (Variation::ChangeTarget1 | Variation::ChangeTarget2)) => {
                if let Some((dist_m, turn_rad)) = v.target_change() {
                    world_from_target =
                        scene::changed_target(&world_from_target, dist_m, turn_rad, &mut vrng);
                }
            }
            _ => {}
        }
        for (mesh, texture, double_sided) in &task.target.parts {
            statics.push(Drawable {
                mesh: mesh.clone(),
                texture: *texture,
                double_sided: *double_sided,
                world_from_object: world_from_target,
            });
        }
        let camera = Camera::look_at(config.intrinsics, eye, look, Vector3::z())?;
        let mut lighting = Lighting::default();
        let mut tool_extras = Vec::new();
        let mut stick = |kind: TextureKind, salt: u64| {
            textures.push(Texture::generate(kind, seed ^ salt));
            textures.len() - 1
        };
        match config.variation {
            Some(Variation::ToolOcclusion) => {
                let goal = task.goal_pose(&world_from_target);
                let mesh = scene::tool_card(&task, &goal, &eye, &mut vrng)?;
                tool_extras.push(Drawable {
                    mesh,
                    texture: stick(
                        TextureKind::PrintedPlastic {
                            base: [245, 245, 240],
                            ink: [20, 140, 60],
                        },
                        5,
                    ),
                    double_sided: false,
                    world_from_object: Isometry3::identity(),
                });
            }
            Some(Variation::TargetOcclusion) => {
                let mesh = scene::target_card(&task, &world_from_target, &eye, &mut vrng)?;
                statics.push(Drawable {
                    mesh,
                    texture: stick(
                        TextureKind::PrintedPlastic {
                            base: [235, 235, 240],
                            ink: [170, 20, 120],
                        },
                        6,
                    ),
                    double_sided: false,
                    world_from_object: world_from_target,
                });
            }
            Some(Variation::ExtraObject) => {
                let extra = scene::extra_object(&task, &world_from_target, &mut vrng);
                statics.push(Drawable {
                    mesh: extra.mesh,
                    texture: stick(extra.texture, 7),
                    double_sided: false,
                    world_from_object: extra.world_from_object,
                });
            }
            Some(Variation::OppositeLight) => {
                lighting.spotlight = Some(scene::opposite_lamp(&lighting, &world_from_target));
            }
            _ => {}
        }
        let renderer = Renderer::new(
            config.intrinsics,
            RenderSettings {
                noise_sigma_dn: config.noise_sigma_dn,
                ..Default::default()
            },
        )?;
        let hand = [fist_mesh(), pinch_mesh(&task)];
        Ok(Self {
            lighting,
            textures,
            statics,
            tool_extras,
            hand,
            forearm: Mesh::capsule(0.03, 0.40, 12, 0.1),
            occluder: {
                let mut m = Mesh::cuboid([0.16, 0.01, 0.22], 0.2);
                m.append(
                    &Mesh::cylinder(0.008, 0.5, 8, 0.1),
                    &Isometry3::translation(0.0, 0.0, 0.1),
                );
                m
            },
            skin,
            occluder_texture,
            renderer,
            world_from_target,
            camera,
            task,
            config,
            robot: None,
        })
    }

    /// Adds the Gen3 (base placed behind the target, facing the camera) holding the tool with
    /// `grasp_offset` applied to the nominal grasp (the per-trial displacement of 6.5 / 7.5).
    pub fn attach_robot(&mut self, grasp_offset: Isometry3<f64>) -> Result<&RobotRig> {
        let grasp_from_effector = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.0),
            grasp_to_gripper(self.task.grip),
        );
        let effector_from_tool =
            (self.task.tool_from_grasp * grasp_offset * grasp_from_effector).inverse();
        let arm = geotask_kinova::Gen3::new().map_err(|e| Error::Unsupported {
            what: format!("Gen3 model: {e}"),
        })?;
        let mut link_textures = Vec::new();
        for link in &arm.visual.links {
            let c = link.rgb.map(|v| (v.clamp(0.0, 1.0) * 255.0) as u8);
            self.textures
                .push(Texture::generate(TextureKind::Plain { base: c }, 77));
            link_textures.push(self.textures.len() - 1);
        }
        let mut gripper = Mesh::cuboid([0.06, 0.09, 0.05], 0.1)
            .transformed(&Isometry3::translation(0.0, 0.0, -0.045));
        for side in [-1.0, 1.0] {
            gripper.append(
                &Mesh::cuboid([0.02, 0.012, 0.06], 0.1),
                &Isometry3::translation(0.0, side * 0.03, -0.0),
            );
        }
        // The base stands where variant A's goal is reached with the effector at the same
        // place relative to it: every object of a task is then held at its goal within the
        // Gen3's reach by construction (docs/SIM.md "The robot"). Hammers C and D, with longer
        // handles, otherwise put the goal (C) or robot-random's centre above it (D) 1-3 cm
        // beyond reach. For variant A the shift is exactly zero.
        let shift = self.goal_effector_shift(&grasp_from_effector)?;
        self.robot = Some(RobotRig {
            arm,
            world_from_base: Isometry3::from_parts(
                Translation3::from(Vector3::new(0.0, 0.62, 0.0) + shift),
                UnitQuaternion::from_scaled_axis(Vector3::z() * -std::f64::consts::FRAC_PI_2),
            ),
            effector_from_tool,
            link_textures,
            gripper,
        });
        self.robot.as_ref().ok_or_else(|| Error::Unsupported {
            what: "robot".into(),
        })
    }

    /// How far the effector's goal position (the tool at its goal, held at the nominal grasp)
    /// of this task's object lies from variant A's, horizontally (world frame, m).
    fn goal_effector_shift(&self, grasp_from_effector: &Isometry3<f64>) -> Result<Vector3<f64>> {
        let effector_goal = |task: &TaskScene| {
            (task.world_from_target
                * task.target_from_tool_goal
                * task.tool_from_grasp
                * grasp_from_effector)
                .translation
                .vector
        };
        if self.task.variant == ObjectVariant::A {
            return Ok(Vector3::zeros());
        }
        let reference = TaskScene::new(self.task.name, ObjectVariant::A, 0)?;
        let mut shift = effector_goal(&self.task) - effector_goal(&reference);
        // On the floor: only the horizontal part moves the base.
        shift.z = 0.0;
        Ok(shift)
    }

    /// The attached robot, if any.
    pub fn robot(&self) -> Option<&RobotRig> {
        self.robot.as_ref()
    }

    /// The tool pose for joint positions `q` of the attached robot.
    pub fn robot_tool_pose(&self, q: &[f64]) -> Result<Isometry3<f64>> {
        let rig = self.robot.as_ref().ok_or_else(|| Error::Unsupported {
            what: "robot_tool_pose without attach_robot".into(),
        })?;
        let base_from_effector = rig
            .arm
            .chain
            .base_from_effector(q)
            .map_err(|e| invalid("q", e.to_string()))?;
        Ok(rig.world_from_base * base_from_effector * rig.effector_from_tool)
    }

    /// The occlusion variation's occluder (a cardboard sign on a pole) at crossing progress
    /// `k` in `[0, 1]`: it moves from 35 cm left to 35 cm right of the camera-to-target line,
    /// 45% of the way from the camera to the target. `None` in worlds without the variation
    /// or outside `[0, 1]`.
    pub fn occluder_pose(&self, k: f64) -> Option<Isometry3<f64>> {
        if self.config.variation != Some(Variation::Occlusion) || !(0.0..=1.0).contains(&k) {
            return None;
        }
        let eye = self.camera.world_from_camera.translation.vector;
        let target = self.world_from_target.translation.vector;
        let mid = eye + (target - eye) * 0.45;
        Some(Isometry3::translation(
            mid.x - 0.35 + 0.7 * k,
            mid.y,
            mid.z - 0.05,
        ))
    }

    /// The lighting of a frame (with the illumination variation's spotlight when on).
    pub fn frame_lighting(&self, spotlight_on: bool) -> Lighting {
        if spotlight_on {
            let t = self.world_from_target.translation.vector;
            Lighting {
                ambient: 0.18,
                sun_intensity: 0.35,
                tint: [1.12, 1.0, 0.82],
                spotlight: Some(Spotlight {
                    position_world: [t.x - 0.35, t.y - 0.2, 0.9],
                    direction_world: [0.35, 0.2, -0.9],
                    inner_rad: 0.18,
                    outer_rad: 0.42,
                    intensity: 0.9,
                }),
                ..self.lighting
            }
        } else {
            self.lighting
        }
    }

    /// Renders one frame and its ground truth.
    pub fn render(&mut self, state: &FrameState) -> Result<(RgbFrame, FrameTruth)> {
        let lighting = self.frame_lighting(state.spotlight_on);
        let world_from_grasp = state.world_from_tool * self.task.tool_from_grasp;
        let mut robot_meshes: Vec<(Mesh, usize)> = Vec::new();
        match &state.holder {
            Holder::None => {}
            Holder::Hand => {
                // Forearm from the wrist towards a shoulder up and behind the workspace.
                let wrist = world_from_grasp
                    * Point3::new(
                        0.0,
                        0.0,
                        if self.task.grip == Grip::Pinch {
                            0.06
                        } else {
                            0.03
                        },
                    );
                let dir = Vector3::new(0.25, 0.55, 0.8).normalize();
                robot_meshes.push((
                    self.forearm.transformed(&Isometry3::from_parts(
                        Translation3::from(wrist.coords),
                        look_rotation(dir),
                    )),
                    self.skin,
                ));
            }
            Holder::Robot(q) => {
                let rig = self.robot.as_ref().ok_or_else(|| Error::Unsupported {
                    what: "Holder::Robot without attach_robot".into(),
                })?;
                let poses = rig
                    .arm
                    .chain
                    .forward(q)
                    .map_err(|e| invalid("q", e.to_string()))?;
                let placed = rig
                    .arm
                    .visual
                    .placed(&poses)
                    .map_err(|e| invalid("q", e.to_string()))?;
                for (link, shape) in placed {
                    let tex = rig.link_textures.get(link).copied().unwrap_or(self.skin);
                    let mesh = match shape {
                        geotask_kinova::Shape::Capsule {
                            start,
                            end,
                            radius_m,
                        } => {
                            let d = end - start;
                            let len = d.norm();
                            let pose = Isometry3::from_parts(
                                Translation3::from(start.coords),
                                if len > 1e-9 {
                                    look_rotation(d / len)
                                } else {
                                    UnitQuaternion::identity()
                                },
                            );
                            Mesh::capsule(radius_m, len, 14, 0.2)
                                .transformed(&(rig.world_from_base * pose))
                        }
                        geotask_kinova::Shape::Cuboid {
                            frame_from_box,
                            half_extents_m,
                        } => Mesh::cuboid((half_extents_m * 2.0).into(), 0.2)
                            .transformed(&(rig.world_from_base * frame_from_box)),
                    };
                    robot_meshes.push((mesh, tex));
                }
                let world_from_effector = state.world_from_tool * rig.effector_from_tool.inverse();
                robot_meshes.push((
                    rig.gripper.transformed(&world_from_effector),
                    rig.link_textures.last().copied().unwrap_or(self.skin),
                ));
            }
        }
        let mut items: Vec<DrawItem<'_>> = Vec::with_capacity(self.statics.len() + 8);
        for d in &self.statics {
            items.push(DrawItem {
                mesh: &d.mesh,
                texture: &self.textures[d.texture],
                world_from_object: d.world_from_object,
                double_sided: d.double_sided,
            });
        }
        for (mesh, texture, double_sided) in &self.task.tool.parts {
            items.push(DrawItem {
                mesh,
                texture: &self.textures[*texture],
                world_from_object: state.world_from_tool,
                double_sided: *double_sided,
            });
        }
        for d in &self.tool_extras {
            items.push(DrawItem {
                mesh: &d.mesh,
                texture: &self.textures[d.texture],
                world_from_object: state.world_from_tool * d.world_from_object,
                double_sided: d.double_sided,
            });
        }
        if state.holder == Holder::Hand {
            let mesh = if self.task.grip == Grip::Fist {
                &self.hand[0]
            } else {
                &self.hand[1]
            };
            items.push(DrawItem {
                mesh,
                texture: &self.textures[self.skin],
                world_from_object: world_from_grasp,
                double_sided: false,
            });
        }
        for (mesh, tex) in &robot_meshes {
            items.push(DrawItem {
                mesh,
                texture: &self.textures[*tex],
                world_from_object: Isometry3::identity(),
                double_sided: false,
            });
        }
        if let Some(pose) = state.world_from_occluder {
            items.push(DrawItem {
                mesh: &self.occluder,
                texture: &self.textures[self.occluder_texture],
                world_from_object: pose,
                double_sided: false,
            });
        }
        // Roughly front to back (occluder, holder, tool, target, distractors, wall, table), so
        // that the depth test rejects hidden samples before they are shaded.
        items.reverse();
        let noise_seed = self
            .config
            .seed
            .wrapping_mul(0x9E37_79B9)
            .wrapping_add(u64::from(state.frame_index));
        // The ground truth asks which points are visible in the rendered depth. A dry run of
        // `truth` collects them (whether it asks about a point depends only on projections, so
        // the second run asks the same points in the same order), and the renderer answers
        // them band by band instead of keeping a whole-frame depth buffer (faster: docs/SIM.md).
        let mut probes = Vec::new();
        self.truth(state, &mut |p| {
            probes.push(*p);
            false
        });
        let (frame, seen) = self.renderer.render_probed(
            &self.camera,
            &lighting,
            &items,
            noise_seed,
            &probes,
            VISIBILITY_TOLERANCE_M,
        )?;
        drop(items);
        let mut seen = seen.into_iter();
        let truth = self.truth(state, &mut |_| seen.next().unwrap_or(false));
        Ok((frame, truth))
    }

    /// The ground truth of `state`; `is_visible` says whether a world point is visible in the
    /// rendered frame (asked only about points that project into the image).
    fn truth(
        &self,
        state: &FrameState,
        is_visible: &mut dyn FnMut(&Point3<f64>) -> bool,
    ) -> FrameTruth {
        let pose = |b: Body| {
            if b == Body::Tool {
                state.world_from_tool
            } else {
                self.world_from_target
            }
        };
        let mut points = Vec::new();
        for part in &self.task.points {
            for (i, p) in part.points_m.iter().enumerate() {
                let w = pose(part.body) * Point3::from(*p);
                let (u, v, depth, ok) = match self.camera.project(&w) {
                    Some(pr) => (
                        pr.u_px,
                        pr.v_px,
                        pr.depth_m,
                        self.camera.in_image(pr.u_px, pr.v_px),
                    ),
                    None => (f64::NAN, f64::NAN, 0.0, false),
                };
                let visible = ok && is_visible(&w);
                points.push(PointTruth {
                    part: part.name.clone(),
                    body: part.body,
                    index: i,
                    u_px: finite(u),
                    v_px: finite(v),
                    depth_m: depth,
                    visible,
                });
            }
        }
        let mut segments = Vec::new();
        for part in &self.task.edges {
            for (i, s) in part.segments_m.iter().enumerate() {
                let (a, b) = (
                    pose(part.body) * Point3::from(s[0]),
                    pose(part.body) * Point3::from(s[1]),
                );
                let ends = [a, b].map(|p| {
                    self.camera
                        .project(&p)
                        .map(|pr| [pr.u_px, pr.v_px])
                        .unwrap_or([0.0, 0.0])
                });
                let seen = (0..9)
                    .filter(|k| {
                        let p = a + (b - a) * (f64::from(*k) / 8.0);
                        self.camera
                            .project(&p)
                            .is_some_and(|pr| self.camera.in_image(pr.u_px, pr.v_px))
                            && is_visible(&p)
                    })
                    .count();
                let frac = seen as f64 / 9.0;
                segments.push(SegmentTruth {
                    part: part.name.clone(),
                    body: part.body,
                    index: i,
                    endpoints_px: ends,
                    visible_fraction: frac,
                    visible: frac >= 0.5,
                });
            }
        }
        let primary_px = |name: &str| {
            points
                .iter()
                .find(|p| p.part == name && p.index == 0)
                .map(|p| [p.u_px, p.v_px])
        };
        let primary_seg = |name: &str| {
            segments
                .iter()
                .find(|s| s.part == name && s.index == 0)
                .map(|s| s.endpoints_px)
        };
        let constraints = self
            .task
            .constraints
            .iter()
            .map(|c| {
                let image_error = match c {
                    ConstraintSpec::PointToPoint { tool, target } => {
                        match (primary_px(tool), primary_px(target)) {
                            (Some(a), Some(b)) => (a[0] - b[0]).hypot(a[1] - b[1]),
                            _ => 0.0,
                        }
                    }
                    ConstraintSpec::PointToLine { tool, target } => {
                        match (primary_px(tool), primary_seg(target)) {
                            (Some(p), Some([s0, s1])) => point_line_distance(p, s0, s1),
                            _ => 0.0,
                        }
                    }
                    ConstraintSpec::LineToLine { tool, target } => {
                        match (primary_seg(tool), primary_seg(target)) {
                            (Some(a), Some(b)) => line_sine(a, b),
                            _ => 0.0,
                        }
                    }
                };
                ConstraintTruth {
                    spec: c.clone(),
                    image_error: finite(image_error),
                }
            })
            .collect();
        let (position_error_m, angle_error_rad) = self
            .task
            .task_error(&state.world_from_tool, &self.world_from_target);
        FrameTruth {
            schema_version: TRUTH_SCHEMA_VERSION,
            frame_index: state.frame_index,
            time_secs: state.time_secs,
            task: self.task.name.as_str().to_owned(),
            world_from_camera: PoseTruth::from(&self.camera.world_from_camera),
            world_from_tool: PoseTruth::from(&state.world_from_tool),
            world_from_target: PoseTruth::from(&self.world_from_target),
            joint_positions_rad: match &state.holder {
                Holder::Robot(q) => Some(q.clone()),
                _ => None,
            },
            points,
            segments,
            constraints,
            position_error_m,
            angle_error_rad,
            success: position_error_m <= self.task.success.max_position_error_m
                && angle_error_rad <= self.task.success.max_angle_error_rad,
        }
    }
}

/// Non-finite values become 0 in the ground truth (JSON has no NaN); visibility says why.
fn finite(v: f64) -> f64 {
    if v.is_finite() { v } else { 0.0 }
}

fn point_line_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len = dx.hypot(dy);
    if len < 1e-12 {
        return (p[0] - a[0]).hypot(p[1] - a[1]);
    }
    ((p[0] - a[0]) * dy - (p[1] - a[1]) * dx).abs() / len
}

fn line_sine(a: [[f64; 2]; 2], b: [[f64; 2]; 2]) -> f64 {
    let d1 = [a[1][0] - a[0][0], a[1][1] - a[0][1]];
    let d2 = [b[1][0] - b[0][0], b[1][1] - b[0][1]];
    let n = d1[0].hypot(d1[1]) * d2[0].hypot(d2[1]);
    if n < 1e-12 {
        0.0
    } else {
        ((d1[0] * d2[1] - d1[1] * d2[0]) / n).abs()
    }
}

/// Rotation from the grasp frame to the gripper (Gen3 effector z = approach direction).
fn grasp_to_gripper(grip: Grip) -> UnitQuaternion<f64> {
    match grip {
        // Approach the handle from above: effector z = grasp -z, fingers closing along grasp y.
        Grip::Fist => UnitQuaternion::from_scaled_axis(Vector3::x() * std::f64::consts::PI),
        Grip::Pinch => UnitQuaternion::from_scaled_axis(Vector3::x() * std::f64::consts::PI),
    }
}

/// A fist around a handle along the grasp frame's x axis.
fn fist_mesh() -> Mesh {
    let mut m =
        Mesh::cuboid([0.08, 0.05, 0.058], 0.1).transformed(&Isometry3::translation(0.0, 0.0, 0.01));
    for i in 0..4 {
        let x = -0.03 + 0.02 * f64::from(i);
        let knuckle = Mesh::cylinder(0.0105, 0.05, 10, 0.1);
        m.append(
            &knuckle,
            &Isometry3::from_parts(
                Translation3::new(x, -0.025, 0.0),
                UnitQuaternion::from_scaled_axis(Vector3::x() * -std::f64::consts::FRAC_PI_2),
            ),
        );
    }
    // Thumb along the handle on top.
    let thumb = Mesh::capsule(0.011, 0.05, 10, 0.1);
    m.append(
        &thumb,
        &Isometry3::from_parts(
            Translation3::new(-0.04, -0.012, 0.036),
            UnitQuaternion::from_scaled_axis(Vector3::y() * -std::f64::consts::FRAC_PI_2),
        ),
    );
    m
}

/// Thumb and fingers from above, pinching the tool across grasp y.
fn pinch_mesh(task: &TaskScene) -> Mesh {
    // Half-width of the tool at the grasp, along grasp y.
    let grasp_from_tool = task.tool_from_grasp.inverse();
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    for (mesh, _, _) in &task.tool.parts {
        for p in &mesh.positions {
            let q =
                grasp_from_tool * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            if q.x.abs() < 0.03 && q.z.abs() < 0.04 {
                lo = lo.min(q.y);
                hi = hi.max(q.y);
            }
        }
    }
    let half = if lo < hi {
        lo.abs().min(hi.abs()).clamp(0.004, 0.04)
    } else {
        0.01
    };
    let mut m = Mesh::cuboid([0.065, 0.085, 0.03], 0.1)
        .transformed(&Isometry3::translation(0.0, 0.0, 0.055));
    for (side, n) in [(-1.0, 1), (1.0, 2)] {
        for k in 0..n {
            let x = if n == 1 {
                0.0
            } else {
                -0.012 + 0.024 * f64::from(k)
            };
            m.append(
                &Mesh::capsule(0.0085, 0.05, 10, 0.1),
                &Isometry3::translation(x, side * (half + 0.0085), -0.01),
            );
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ground_truth_agrees_with_the_camera_model() {
        let mut cfg = WorldConfig::new(TaskName::Hammering);
        cfg.intrinsics = Intrinsics::new(160, 120, 131.25, 131.25, 79.5, 59.5).unwrap();
        let mut w = World::new(cfg).unwrap();
        let goal = w.task.goal_pose(&w.world_from_target);
        let state = FrameState {
            frame_index: 0,
            time_secs: 0.0,
            world_from_tool: goal,
            holder: Holder::Hand,
            world_from_occluder: None,
            spotlight_on: false,
        };
        let (frame, truth) = w.render(&state).unwrap();
        assert_eq!((frame.width, frame.height), (160, 120));
        assert!(truth.success);
        for p in &truth.points {
            let part = w.task.point_part(&p.part).unwrap();
            let body = if p.body == Body::Tool {
                goal
            } else {
                w.world_from_target
            };
            let world = body * Point3::from(part.points_m[p.index]);
            let cam = w.camera.world_from_camera.inverse() * world;
            let k = w.camera.intrinsics;
            assert!((p.u_px - (k.fx * cam.x / cam.z + k.cx)).abs() < 1e-9);
            assert!((p.v_px - (k.fy * cam.y / cam.z + k.cy)).abs() < 1e-9);
        }
        // At the goal the hammer face touches the nail head: PP image error is tiny.
        assert!(
            truth.constraints[0].image_error < 3.0,
            "{:?}",
            truth.constraints[0]
        );
        assert!(truth.constraints[1].image_error < 0.05);
        let json = serde_json::to_string(&truth).unwrap();
        let back: FrameTruth = serde_json::from_str(&json).unwrap();
        assert_eq!(back.points.len(), truth.points.len());
        assert_eq!(back.constraints[0].spec, truth.constraints[0].spec);
        assert!((back.points[1].u_px - truth.points[1].u_px).abs() < 1e-9);
    }
}
