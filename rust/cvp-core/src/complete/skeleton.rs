//! The source's skeleton as the completion reads it: the dominant joint of every main-surface
//! vertex, which joints deform, and the character's up and facing directions.
//!
//! Up and facing come from the joint names and the skin, in skin space, by the rules of the
//! previews' `character_frame` (without their snapping to world axes): up is the skin axis
//! (±x, ±y, ±z) along which the feet are lowest (feet stand at the bottom of a character, biped
//! or quadruped, while along its length or width they sit in the middle); facing is left × up
//! from the joints named left and right, else where the toes point, else where the head sits
//! off the body's centre.

use glam::DVec3;

use super::SourceSkeleton;
use crate::error::{CvpError, Result};
use crate::mesh::surface::PreparedSurface;

/// Words that make a joint a foot (prefixes of a name's tokens).
const FOOT_WORDS: [&str; 6] = ["foot", "toe", "paw", "ankle", "ball", "heel"];
/// Tokens of IK handles and controls, which may float anywhere.
const NOT_FOOT_WORDS: [&str; 5] = ["ik", "pole", "target", "ctrl", "control"];

/// A joint name's lower-case tokens: split at non-alphanumerics and at case changes
/// (`b_LeftFoot01_017` → b, left, foot01, 017; `UpperArmL` → upper, arm, l; `thigh.l` → thigh, l).
pub fn name_tokens(name: &str) -> Vec<String> {
    let mut out = Vec::new();
    for part in name.split(|c: char| !c.is_ascii_alphanumeric()) {
        let ch: Vec<char> = part.chars().collect();
        let mut i = 0;
        while i < ch.len() {
            let lower = |c: char| c.is_ascii_lowercase() || c.is_ascii_digit();
            let start = i;
            if ch[i].is_ascii_uppercase() {
                let mut j = i;
                while j < ch.len() && ch[j].is_ascii_uppercase() {
                    j += 1;
                }
                if j - i == 1 || j == ch.len() || !ch[j].is_ascii_lowercase() {
                    if j - i == 1 {
                        // One capital starts a word: "Foot", or stands alone: "L".
                        i = j;
                        while i < ch.len() && lower(ch[i]) {
                            i += 1;
                        }
                    } else {
                        // An acronym up to a digit or the end: "IK", "FFB".
                        i = j;
                    }
                } else {
                    // "IKFoot": the acronym ends before the capital that starts the next word.
                    i = j - 1;
                }
            } else {
                while i < ch.len() && lower(ch[i]) {
                    i += 1;
                }
            }
            out.push(ch[start..i].iter().collect::<String>().to_ascii_lowercase());
        }
    }
    out
}

/// +1 for a joint named as the character's left, −1 for its right, 0 otherwise.
fn side(name: &str) -> i32 {
    let t = name_tokens(name);
    let left = t.iter().any(|w| w == "l" || w == "left");
    let right = t.iter().any(|w| w == "r" || w == "right");
    i32::from(left) - i32::from(right)
}

/// Joints named foot, toe, paw, ankle, ball or heel (not IK handles); without any, the leaf
/// joints of chains named leg.
pub fn foot_joints(names: &[String], parents: &[i32]) -> Vec<usize> {
    let tokens: Vec<Vec<String>> = names.iter().map(|n| name_tokens(n)).collect();
    let not_handle = |t: &[String]| !t.iter().any(|w| NOT_FOOT_WORDS.contains(&w.as_str()));
    let feet: Vec<usize> = (0..names.len())
        .filter(|&j| {
            tokens[j]
                .iter()
                .any(|w| FOOT_WORDS.iter().any(|f| w.starts_with(f)))
                && not_handle(&tokens[j])
        })
        .collect();
    if !feet.is_empty() {
        return feet;
    }
    let mut has_child = vec![false; names.len()];
    for &p in parents {
        if p >= 0 {
            has_child[p as usize] = true;
        }
    }
    (0..names.len())
        .filter(|&j| {
            !has_child[j] && tokens[j].iter().any(|w| w.contains("leg")) && not_handle(&tokens[j])
        })
        .collect()
}

const AXES: [DVec3; 6] = [
    DVec3::X,
    DVec3::Y,
    DVec3::Z,
    DVec3::NEG_X,
    DVec3::NEG_Y,
    DVec3::NEG_Z,
];

/// (up, facing) in skin space, unit and perpendicular (module docs). `verts` are the skin's
/// vertices, `dominant[v]` their dominant joints (−1: none).
pub fn skeleton_frame(
    names: &[String],
    parents: &[i32],
    joints: &[DVec3],
    verts: &[DVec3],
    dominant: &[i32],
) -> (DVec3, DVec3) {
    let feet = foot_joints(names, parents);
    let (lo, hi) = crate::mesh::bounding_box(verts);
    let up = if feet.is_empty() {
        DVec3::Y
    } else {
        let on: Vec<DVec3> = verts
            .iter()
            .zip(dominant)
            .filter(|&(_, &d)| d >= 0 && feet.contains(&(d as usize)))
            .map(|(&p, _)| p)
            .collect();
        let at = if on.is_empty() {
            feet.iter().map(|&j| joints[j]).sum::<DVec3>() / feet.len() as f64
        } else {
            on.iter().sum::<DVec3>() / on.len() as f64
        };
        let score = |a: DVec3| {
            let (l, h) = (lo.dot(a).min(hi.dot(a)), lo.dot(a).max(hi.dot(a)));
            (at.dot(a) - l) / (h - l).max(1e-30)
        };
        let mut best = AXES[0];
        for &a in &AXES[1..] {
            if score(a) < score(best) {
                best = a;
            }
        }
        best
    };
    let flat = |v: DVec3| v - v.dot(up) * up;
    let size = (hi - lo).max_element().max(f64::MIN_POSITIVE);
    let mean = |js: &[usize]| js.iter().map(|&j| joints[j]).sum::<DVec3>() / js.len() as f64;
    let sides: Vec<i32> = names.iter().map(|n| side(n)).collect();
    let left: Vec<usize> = (0..names.len()).filter(|&j| sides[j] > 0).collect();
    let right: Vec<usize> = (0..names.len()).filter(|&j| sides[j] < 0).collect();
    let mut facing = None;
    if !left.is_empty() && !right.is_empty() {
        let l = flat(mean(&left) - mean(&right));
        if l.length() > 0.01 * size {
            facing = Some(l.cross(up).normalize());
        }
    }
    if facing.is_none() {
        let toes: Vec<usize> = feet
            .iter()
            .copied()
            .filter(|&j| parents[j] >= 0 && feet.contains(&(parents[j] as usize)))
            .collect();
        if !toes.is_empty() {
            let ahead = flat(
                toes.iter()
                    .map(|&j| joints[j] - joints[parents[j] as usize])
                    .sum::<DVec3>()
                    / toes.len() as f64,
            );
            if ahead.length() > 0.01 * size {
                facing = Some(ahead.normalize());
            }
        }
    }
    if facing.is_none() {
        if let Some(h) =
            (0..names.len()).find(|&j| name_tokens(&names[j]).iter().any(|w| w == "head"))
        {
            let centre = verts.iter().sum::<DVec3>() / verts.len().max(1) as f64;
            let ahead = flat(joints[h] - centre);
            if ahead.length() > 0.05 * size {
                facing = Some(ahead.normalize());
            }
        }
    }
    let facing = facing.unwrap_or_else(|| {
        *AXES
            .iter()
            .find(|a| a.dot(up).abs() < 0.5)
            .expect("an axis perpendicular to another")
    });
    (up, facing)
}

impl SourceSkeleton {
    /// The skeleton of a skinned source on its prepared `surface`: joint `names`, `parents`
    /// (−1 for roots) and bind `positions` (skin space, the surface's coordinates), and per raw
    /// vertex up to 8 influences (`joints`, `weights`). The dominant joint of a vertex is the one
    /// with the largest summed weight (ties: the lower index); a joint deforms when some vertex
    /// weighs it; up and facing by [`skeleton_frame`].
    pub fn from_skinning(
        names: Vec<String>,
        parents: Vec<i32>,
        positions: Vec<DVec3>,
        joints: &[[u16; 8]],
        weights: &[[f32; 8]],
        surface: &PreparedSurface,
    ) -> Result<Self> {
        let n = names.len();
        if joints.len() != surface.raw_vertex_count || weights.len() != joints.len() {
            return Err(CvpError::argument(
                "skeleton",
                format!(
                    "{} joint and {} weight rows for {} source vertices",
                    joints.len(),
                    weights.len(),
                    surface.raw_vertex_count
                ),
            ));
        }
        let mut deforming = vec![false; n];
        let mut raw_dominant = Vec::with_capacity(joints.len());
        for (js, ws) in joints.iter().zip(weights) {
            let mut sums: Vec<(u16, f64)> = Vec::with_capacity(8);
            for (&j, &w) in js.iter().zip(ws) {
                if w <= 0.0 {
                    continue;
                }
                if j as usize >= n {
                    return Err(CvpError::argument(
                        "skeleton",
                        format!("joint index {j} is out of range ({n} joints)"),
                    ));
                }
                deforming[j as usize] = true;
                match sums.iter_mut().find(|s| s.0 == j) {
                    Some(s) => s.1 += w as f64,
                    None => sums.push((j, w as f64)),
                }
            }
            let best = sums
                .iter()
                .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
                .map_or(-1, |s| s.0 as i32);
            raw_dominant.push(best);
        }
        let dominant: Vec<i32> = surface
            .raw_of_main_vertex()
            .iter()
            .map(|&r| raw_dominant[r as usize])
            .collect();
        let (up, facing) = skeleton_frame(
            &names,
            &parents,
            &positions,
            &surface.main_positions,
            &dominant,
        );
        Ok(SourceSkeleton {
            names,
            parents,
            positions,
            deforming,
            dominant,
            up,
            facing,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_split_like_the_previews() {
        let t = |s: &str| name_tokens(s).join(" ");
        assert_eq!(t("b_LeftFoot01_017"), "b left foot01 017");
        assert_eq!(t("UpperArmL"), "upper arm l");
        assert_eq!(t("thigh.l"), "thigh l");
        assert_eq!(t("IKFoot.R"), "ik foot r");
        assert_eq!(t("FFB.L"), "ffb l");
        assert_eq!(t("leg_joint_L_2"), "leg joint l 2");
        assert_eq!(t("Skeleton_arm_joint_R__2_"), "skeleton arm joint r 2");
        assert_eq!(t("mixamorig:LeftToeBase"), "mixamorig left toe base");
    }

    #[test]
    fn a_z_up_biped_facing_minus_y_is_read_from_its_names_and_feet() {
        // Blender's convention: z up, the character faces −y, its left at +x.
        let names: Vec<String> = ["Hips", "Foot.L", "Foot.R", "Head"]
            .map(String::from)
            .to_vec();
        let parents = vec![-1, 0, 0, 0];
        let joints = vec![
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(0.2, 0.0, 0.05),
            DVec3::new(-0.2, 0.0, 0.05),
            DVec3::new(0.0, 0.0, 1.7),
        ];
        let verts = vec![
            DVec3::new(0.2, 0.0, 0.0),
            DVec3::new(-0.2, 0.0, 0.0),
            DVec3::new(0.0, 0.1, 1.8),
            DVec3::new(0.3, 0.1, 1.0),
            DVec3::new(-0.3, -0.1, 1.0),
        ];
        let dominant = vec![1, 2, 3, 0, 0];
        let (up, facing) = skeleton_frame(&names, &parents, &joints, &verts, &dominant);
        assert_eq!(up, DVec3::Z);
        assert!((facing - DVec3::NEG_Y).length() < 1e-12, "{facing}");
    }
}
