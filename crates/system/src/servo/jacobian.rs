//! The calibrated IBVS reference's true `dE/dq` from the simulator's camera and arm model.

use super::*;

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The true `dE/dq` (columns = controlled joints) from the camera model, the true depths and the
/// arm's kinematics: the calibrated IBVS reference.
pub(super) fn true_jacobian(
    world: &World,
    chain: &geotask_kinova::Chain,
    q: &[f64],
    specs: &[ConstraintSpec],
    task: &Task,
    joints: &[usize],
    size: ImageSize,
) -> Result<DMatrix<f64>> {
    let rig = world.robot().ok_or(Error::InvalidParam {
        field: "robot",
        reason: "not attached".into(),
    })?;
    let base_from_effector = chain.base_from_effector(q)?;
    let j6 = chain.jacobian(q)?;
    let world_from_tool = world.robot_tool_pose(q)?;
    let camera = world.camera;
    let k = camera.intrinsics;
    let camera_from_world = camera.world_from_camera.inverse();
    let r_cam_base = (camera_from_world.rotation * rig.world_from_base.rotation)
        .to_rotation_matrix()
        .into_inner();
    // Points of the task's parts in order: (body, point in the body frame).
    let mut parts: Vec<(Body, Point3<f64>)> = Vec::new();
    let scene = &world.task;
    let point_of = |name: &str| {
        scene
            .point_part(name)
            .and_then(|p| p.points_m.first().map(|m| (p.body, Point3::from(*m))))
    };
    let segment_of = |name: &str| {
        scene.edge_part(name).and_then(|e| {
            e.segments_m
                .first()
                .map(|s| (e.body, [Point3::from(s[0]), Point3::from(s[1])]))
        })
    };
    let missing = |name: &str| Error::MissingPart { part: name.into() };
    for spec in specs {
        match spec {
            ConstraintSpec::PointToPoint { tool, target } => {
                parts.push(point_of(tool).ok_or_else(|| missing(tool))?);
                parts.push(point_of(target).ok_or_else(|| missing(target))?);
            }
            ConstraintSpec::PointToLine { tool, target } => {
                parts.push(point_of(tool).ok_or_else(|| missing(tool))?);
                let (b, s) = segment_of(target).ok_or_else(|| missing(target))?;
                parts.extend([(b, s[0]), (b, s[1])]);
            }
            ConstraintSpec::LineToLine { tool, target } => {
                for name in [tool, target] {
                    let (b, s) = segment_of(name).ok_or_else(|| missing(name))?;
                    parts.extend([(b, s[0]), (b, s[1])]);
                }
            }
        }
    }
    let effector_origin = base_from_effector.translation.vector;
    let mut point_jacobians = Vec::with_capacity(parts.len());
    for (body, p_body) in parts {
        if body == Body::Target {
            point_jacobians.push(DMatrix::zeros(2, joints.len()));
            continue;
        }
        let p_world = world_from_tool * p_body;
        let p_base = rig.world_from_base.inverse() * p_world;
        let r = p_base.coords - effector_origin;
        let p_cam = camera_from_world * p_world;
        let m = geotask_uvs::ibvs::moving_point_jacobian(
            p_cam.x / p_cam.z,
            p_cam.y / p_cam.z,
            p_cam.z,
        )?;
        // d(eq. 7.1 coords)/d(normalised camera coords): 2 f / size.
        let scale = nalgebra::Matrix2::new(
            2.0 * k.fx / f64::from(size.width()),
            0.0,
            0.0,
            2.0 * k.fy / f64::from(size.height()),
        );
        let mut jp = DMatrix::zeros(2, joints.len());
        for (c, &j) in joints.iter().enumerate() {
            let v = Vector3::new(j6[(0, j)], j6[(1, j)], j6[(2, j)]);
            let w = Vector3::new(j6[(3, j)], j6[(4, j)], j6[(5, j)]);
            let v_point_base = v - skew(&r) * w;
            let img = scale * (m * (r_cam_base * v_point_base));
            jp[(0, c)] = img[0];
            jp[(1, c)] = img[1];
        }
        point_jacobians.push(jp);
    }
    Ok(geotask_uvs::ibvs::task_jacobian(task, &point_jacobians)?)
}
