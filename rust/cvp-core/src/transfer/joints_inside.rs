//! Joints inside the source stay inside the target.
//!
//! The volume map carries a joint inside the source's surface to a point inside the target's as
//! long as the map is locally faithful. In thin parts (ear and finger tips, a tail's end) a small
//! error of the surface map pushes the image out, and a joint outside the skin bends the mesh
//! around a point in the air. Such a joint is moved to the closest point of the target's surface
//! and from there inwards along its (outward) face normal by its own depth in the source, scaled
//! by the armature's scale; halved up to twice while the point is still outside. A joint that is
//! outside the source too (IK handles, scene roots) is left where the map put it.

use glam::DVec3;

use crate::error::Result;
use crate::mesh::bvh::FaceBvh;
use crate::volume::{surface_distances, winding_numbers};

/// A closed surface: vertices and faces.
pub(super) type Closed<'a> = (&'a [DVec3], &'a [[u32; 3]]);

/// Moves the `joints` (images of `bind_positions`) that are inside `source` but not inside
/// `target` (`inside[j]`) into the target, as the module docs say; updates `inside` and
/// `distance` for those it moves and returns their indices, ascending.
pub(super) fn keep_joints_inside(
    source: Closed<'_>,
    target: Closed<'_>,
    bind_positions: &[DVec3],
    scale: f64,
    joints: &mut [DVec3],
    inside: &mut [bool],
    distance: &mut [f64],
) -> Result<Vec<u32>> {
    let outside: Vec<usize> = (0..joints.len()).filter(|&j| !inside[j]).collect();
    if outside.is_empty() {
        return Ok(Vec::new());
    }
    let at: Vec<DVec3> = outside.iter().map(|&j| bind_positions[j]).collect();
    let in_source = winding_numbers(source.0, source.1, &at)?;
    let depth = surface_distances(source.0, source.1, &at)?;
    let bvh = FaceBvh::new(target.0, target.1);
    let orientation = signed_volume(target).signum();
    let mut moved = Vec::new();
    for (k, &j) in outside.iter().enumerate() {
        if in_source[k] <= 0.5 {
            continue;
        }
        let c = bvh.closest_point(joints[j]);
        let [a, b, d] = target.1[c.face as usize].map(|v| target.0[v as usize]);
        let normal = orientation * (b - a).cross(d - a).normalize_or_zero();
        let on = a * c.bary[0] + b * c.bary[1] + d * c.bary[2];
        let mut step = depth[k] * scale;
        for _ in 0..3 {
            let q = on - normal * step;
            if winding_numbers(target.0, target.1, &[q])?[0] > 0.5 {
                joints[j] = q;
                inside[j] = true;
                distance[j] = bvh.closest_point(q).distance;
                moved.push(j as u32);
                break;
            }
            step *= 0.5;
        }
    }
    Ok(moved)
}

fn signed_volume((v, f): Closed<'_>) -> f64 {
    f.iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| v[i as usize]);
            a.dot(b.cross(c))
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_meshes::bumpy_sphere;

    #[test]
    fn a_joint_mapped_out_of_the_target_moves_back_in_and_one_outside_the_source_stays() {
        let (p, f) = bumpy_sphere(12);
        // Target: the sphere flattened to a thin disc along z, so images near the poles fall out.
        let q: Vec<DVec3> = p.iter().map(|x| DVec3::new(x.x, x.y, 0.2 * x.z)).collect();
        let bind = [
            DVec3::new(0.0, 0.0, 0.8),
            DVec3::new(0.0, 0.0, 3.0),
            DVec3::ZERO,
        ];
        let mut joints = vec![
            DVec3::new(0.0, 0.0, 0.8),
            DVec3::new(0.0, 0.0, 3.0),
            DVec3::ZERO,
        ];
        let mut inside = vec![false, false, true];
        let mut distance = vec![1.0; 3];
        let moved = keep_joints_inside(
            (&p, &f),
            (&q, &f),
            &bind,
            1.0,
            &mut joints,
            &mut inside,
            &mut distance,
        )
        .unwrap();
        assert_eq!(moved, vec![0]);
        assert!(inside[0] && !inside[1] && inside[2]);
        assert!(winding_numbers(&q, &f, &joints[..1]).unwrap()[0] > 0.5);
        // Just below the flattened pole, not pushed through to the other side.
        assert!(joints[0].z > 0.0 && joints[0].z < 0.2, "{}", joints[0]);
        assert_eq!(joints[1], DVec3::new(0.0, 0.0, 3.0));
        assert!(distance[0] < 0.2);
    }
}
