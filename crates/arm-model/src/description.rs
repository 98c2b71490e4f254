//! Reading a URDF into the arm's serial chain: the moving joints from the root link to the tool
//! link, each moving body's inertia with every link fixed to it merged in, and the checks that let
//! the kinematics and dynamics downstream run without panicking.
//!
//! Only revolute and continuous joints move; fixed joints are folded into the next moving joint's
//! origin (on the chain) or merged into the body they hang from (off the chain). Prismatic,
//! floating, planar, spherical and mimic joints are refused with an error naming the joint:
//! Manfred has none, and a silent approximation would make the dynamics wrong.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::JointLimits;

/// A URDF that cannot serve as the arm model. Every variant names the file (or the name the
/// text was given) and the link or joint at fault.
#[derive(Debug, thiserror::Error)]
pub enum UrdfError {
    /// The URDF file cannot be read (missing, not a regular file, over
    /// [`fileio::ReadLimit::TEXT`], not UTF-8); the message names the path.
    #[error("{source}")]
    Read {
        /// The URDF's path.
        file: String,
        /// What the input policy or the OS said.
        source: fileio::InputFileError,
    },
    /// The text is not URDF XML that `urdf-rs` accepts.
    #[error("{file}: not a valid URDF: {message}")]
    Parse {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The parser's message (it carries its own position when it has one).
        message: String,
    },
    /// Two `<link>` elements share a name.
    #[error("{file}: link `{link}` is defined twice")]
    DuplicateLink {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The repeated link name.
        link: String,
    },
    /// Two `<joint>` elements share a name.
    #[error("{file}: joint `{joint}` is defined twice")]
    DuplicateJoint {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The repeated joint name.
        joint: String,
    },
    /// A joint's `<parent>` or `<child>` names a link the file does not define.
    #[error("{file}: joint `{joint}` names {role} link `{link}`, which is not defined")]
    MissingLink {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The joint that names the link.
        joint: String,
        /// `parent` or `child`: which of the joint's elements names it.
        role: &'static str,
        /// The undefined link name.
        link: String,
    },
    /// A link hangs from two joints, so the links do not form a tree.
    #[error("{file}: link `{link}` is the child of two joints, `{first}` and `{second}`")]
    TwoParents {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The link with two parents.
        link: String,
        /// The joint met first in file order.
        first: String,
        /// The joint met second.
        second: String,
    },
    /// Every link is some joint's child.
    #[error("{file}: no root link: every link is some joint's child, so the joints form a loop")]
    NoRoot {
        /// The URDF's path, or the name its text was given.
        file: String,
    },
    /// More than one link is no joint's child: the file holds several robots or a detached
    /// link.
    #[error("{file}: several root links ({roots}): the robot must be one tree")]
    SeveralRoots {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The root links' names, comma-separated, in file order.
        roots: String,
    },
    /// Walking the joints from the tool up, or the tree down from the root, came back to a
    /// link: the joints form a cycle.
    #[error("{file}: joints form a loop through link `{link}`")]
    Loop {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The link at which the walk gave up.
        link: String,
    },
    /// The tool frame the caller asked for is no link of the file.
    #[error("{file}: tool link `{link}` is not defined")]
    UnknownTool {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The requested tool link (`tool_frame` in the arm config).
        link: String,
    },
    /// A prismatic, floating, planar or spherical joint, anywhere in the file (`k` builds the
    /// whole tree, and our dynamics handle only rotations).
    #[error(
        "{file}: joint `{joint}` is {kind}; the arm model supports revolute, continuous and fixed joints"
    )]
    UnsupportedJoint {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The refused joint.
        joint: String,
        /// Its URDF `type`: `prismatic`, `floating`, `planar` or `spherical`.
        kind: String,
    },
    /// A joint with a `<mimic>` element, anywhere in the file.
    #[error("{file}: joint `{joint}` mimics `{target}`; mimic joints are not supported")]
    Mimic {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The mimicking joint.
        joint: String,
        /// The joint it mimics (which need not exist: `k` would panic on that).
        target: String,
    },
    /// A moving joint that is not on the chain from the root to the tool (a second arm, a
    /// gripper finger): the serial-chain dynamics cannot account for it.
    #[error(
        "{file}: joint `{joint}` moves a branch off the chain from `{root}` to `{tool}`; only fixed joints may leave the chain"
    )]
    MovingBranch {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The moving joint off the chain.
        joint: String,
        /// The root link.
        root: String,
        /// The tool link.
        tool: String,
    },
    /// Only fixed joints lie between the root and the tool.
    #[error("{file}: no moving joint between the root `{root}` and the tool `{tool}`")]
    NoJoints {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The root link.
        root: String,
        /// The tool link.
        tool: String,
    },
    /// A joint value that would make the kinematics or dynamics meaningless: a non-finite
    /// origin, a zero axis, bad limits, or (from [`ArmModel::from_description`](crate::ArmModel::from_description))
    /// a joint that moves no inertia about its axis, which makes M(q) singular.
    #[error("{file}: joint `{joint}`: {field} = {value}: {reason}")]
    InvalidJoint {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The joint at fault.
        joint: String,
        /// Which value, in URDF words: `origin xyz`, `axis norm`, `limit velocity`, ...
        field: &'static str,
        /// The offending value (rad, rad/s, N m, m or kg m² as `field` says).
        value: f64,
        /// What it must be instead.
        reason: &'static str,
    },
    /// A link's `<inertial>` is not physical: a negative or non-finite mass, a non-finite
    /// tensor or origin, a negative principal moment or moments that break the triangle
    /// inequality.
    #[error("{file}: link `{link}`: inertial {field}: {reason}")]
    InvalidInertial {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The link at fault.
        link: String,
        /// `mass`, `inertia` or `origin`.
        field: &'static str,
        /// What is wrong, with the offending value.
        reason: String,
    },
    /// The chain has a different number of moving joints than the model's const `N` (or the
    /// arm config lists).
    #[error(
        "{file}: the chain to `{tool}` has {found} moving joints, the model expects {expected}"
    )]
    DofMismatch {
        /// The URDF's path, or the arm config's when the config's joint list is what
        /// disagrees.
        file: String,
        /// The tool link the chain ends at.
        tool: String,
        /// `N`, the joint count the model was built for.
        expected: usize,
        /// The moving joints found.
        found: usize,
    },
    /// `k` sees the moving joints of the chain under other names or in another order than
    /// this crate's walk of the URDF: joint vectors would be applied to the wrong joints, so
    /// the model refuses to be built (a guard on `k`'s tree building, not a URDF mistake).
    #[error(
        "{file}: the chain to `{tool}`: `k` orders its moving joints [{}], the description [{}] (they differ from joint {index} on)",
        .found.join(", "),
        .expected.join(", ")
    )]
    JointOrder {
        /// The URDF's path, or the name its text was given.
        file: String,
        /// The tool link the chain ends at.
        tool: String,
        /// 0-based position, root to tool, of the first joint that differs.
        index: usize,
        /// The description's moving joints, root to tool.
        expected: Vec<String>,
        /// `k`'s moving joints, root to tool.
        found: Vec<String>,
    },
    /// The arm description's `[payload]` cannot be carried by the model (a config built in
    /// code; [`crate::ArmConfig::load`] checks it first).
    #[error("{file}: payload: {source}")]
    Payload {
        /// The arm description.
        file: String,
        /// What the dynamics refused.
        #[source]
        source: crate::dynamics::DynamicsError,
    },
}

/// Mass, centre of mass and rotational inertia of a rigid body, in some body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inertial {
    /// kg
    pub mass: f64,
    /// Centre of mass in the body frame, m.
    pub com: Vector3<f64>,
    /// Inertia tensor about the centre of mass, in the body frame's axes, kg m².
    pub inertia: Matrix3<f64>,
}

impl Inertial {
    /// No body at all: the neutral element of [`Inertial::merged`], what a joint carries
    /// before the links fixed to it are merged in.
    pub const ZERO: Self = Self {
        mass: 0.0,
        com: Vector3::new(0.0, 0.0, 0.0),
        inertia: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// The same body described in a frame in which the current frame sits at `pose`.
    pub fn transformed(&self, pose: &Isometry3<f64>) -> Self {
        let r = pose.rotation.to_rotation_matrix().into_inner();
        Self {
            mass: self.mass,
            com: pose.transform_vector(&self.com) + pose.translation.vector,
            inertia: r * self.inertia * r.transpose(),
        }
    }

    /// The rigid union of two bodies described in the same frame (parallel-axis theorem).
    pub fn merged(&self, other: &Self) -> Self {
        let mass = self.mass + other.mass;
        if mass <= 0.0 {
            // Massless parts carry no inertia worth keeping; their tensors are zero by validation.
            return Self {
                inertia: self.inertia + other.inertia,
                ..Self::ZERO
            };
        }
        let com = (self.com * self.mass + other.com * other.mass) / mass;
        let shift = |b: &Self| {
            let d = b.com - com;
            (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * b.mass
        };
        Self {
            mass,
            com,
            inertia: self.inertia + shift(self) + other.inertia + shift(other),
        }
    }
}

/// One moving joint of the chain and the body it carries.
#[derive(Debug, Clone)]
pub struct JointDescription {
    /// The URDF joint name (what `joints[i].name` in the arm config must match).
    pub name: String,
    /// The URDF link the joint moves (the body frame is this link's frame).
    pub child_link: String,
    /// Pose of the joint frame (at q = 0) in the previous moving body's frame, or in the root
    /// link's frame for the first joint; fixed joints in between are folded in.
    pub origin: Isometry3<f64>,
    /// Rotation axis in the joint (= child body) frame.
    pub axis: Unit<Vector3<f64>>,
    /// The URDF's limits; continuous joints get infinite position limits.
    pub limits: JointLimits,
    /// The body moved by this joint and not by the next one: its child link and every link fixed
    /// to it, in the child link's frame.
    pub body: Inertial,
}

/// The arm as the rest of the crate needs it: a serial chain of moving joints from the root link
/// to the tool link, in f64 and nalgebra 0.33.
#[derive(Debug, Clone)]
pub struct ChainDescription {
    /// The file (or the name given to the text) for error messages.
    pub file: String,
    /// The URDF's `<robot name>`.
    pub robot_name: String,
    /// The one link that is no joint's child; every pose is in its frame.
    pub root_link: String,
    /// The link whose frame is the tool frame (the chain ends here).
    pub tool_link: String,
    /// The moving joints, root to tool; never empty.
    pub joints: Vec<JointDescription>,
    /// Pose of the tool frame in the last moving body's frame.
    pub tool: Isometry3<f64>,
    /// The parsed URDF, for building `k`'s chain.
    pub(crate) robot: urdf_rs::Robot,
}

/// The size bound of a URDF (ours is a few kB; meshes are separate files, never read).
const URDF_LIMIT: fileio::ReadLimit = fileio::ReadLimit {
    max_bytes: fileio::ReadLimit::TEXT.max_bytes,
    what: "a URDF",
};

impl ChainDescription {
    /// Reads the URDF at `path` and extracts the chain ending at `tool_link`.
    pub fn from_file(path: &Path, tool_link: &str) -> Result<Self, UrdfError> {
        let file = path.display().to_string();
        let text =
            fileio::input::read_to_string(path, URDF_LIMIT).map_err(|source| UrdfError::Read {
                file: file.clone(),
                source,
            })?;
        Self::from_str(&text, &file, tool_link)
    }

    /// Parses URDF text; `file` names it in error messages.
    pub fn from_str(text: &str, file: &str, tool_link: &str) -> Result<Self, UrdfError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| UrdfError::Parse {
            file: file.to_owned(),
            message: e.to_string(),
        })?;
        Self::from_robot(robot, file, tool_link)
    }

    /// Names of the moving joints, root to tool.
    pub fn joint_names(&self) -> impl Iterator<Item = &str> {
        self.joints.iter().map(|j| j.name.as_str())
    }

    fn from_robot(robot: urdf_rs::Robot, file: &str, tool_link: &str) -> Result<Self, UrdfError> {
        let tree = Tree::new(&robot, file)?;
        if !tree.links.contains_key(tool_link) {
            return Err(UrdfError::UnknownTool {
                file: file.to_owned(),
                link: tool_link.to_owned(),
            });
        }
        for joint in &robot.joints {
            check_joint(joint, file)?;
        }
        let root = tree.root.to_owned();

        // The joints from the root to the tool, root first.
        let mut path = Vec::new();
        let mut link = tool_link;
        while let Some(&j) = tree.parent_joint.get(link) {
            if path.len() > robot.joints.len() {
                return Err(UrdfError::Loop {
                    file: file.to_owned(),
                    link: link.to_owned(),
                });
            }
            path.push(j);
            link = robot.joints[j].parent.link.as_str();
        }
        path.reverse();
        let moving = |&j: &usize| !matches!(robot.joints[j].joint_type, urdf_rs::JointType::Fixed);
        if !path.iter().any(moving) {
            return Err(UrdfError::NoJoints {
                file: file.to_owned(),
                root,
                tool: tool_link.to_owned(),
            });
        }
        let on_path: HashSet<usize> = path.iter().copied().collect();

        // Walk the whole tree from the root, carrying the body each link belongs to (None: the
        // fixed base) and the link's pose in that body's frame.
        let mut joints: Vec<JointDescription> = Vec::new();
        let mut tool = None;
        let mut stack = vec![(root.as_str(), None::<usize>, Isometry3::identity())];
        let mut visited = 0usize;
        while let Some((link_name, body, pose)) = stack.pop() {
            visited += 1;
            if visited > robot.links.len() {
                return Err(UrdfError::Loop {
                    file: file.to_owned(),
                    link: link_name.to_owned(),
                });
            }
            let link = &robot.links[tree.links[link_name]];
            let inertial = link_inertial(link, file)?;
            if let Some(b) = body {
                joints[b].body = joints[b].body.merged(&inertial.transformed(&pose));
            }
            if link_name == tool_link {
                tool = Some((body, pose));
            }
            for &j in tree
                .children
                .get(link_name)
                .map(Vec::as_slice)
                .unwrap_or(&[])
            {
                let joint = &robot.joints[j];
                let origin = pose * pose_of(&joint.origin);
                let child = joint.child.link.as_str();
                match joint.joint_type {
                    urdf_rs::JointType::Fixed => stack.push((child, body, origin)),
                    _ if !on_path.contains(&j) => {
                        return Err(UrdfError::MovingBranch {
                            file: file.to_owned(),
                            joint: joint.name.clone(),
                            root: root.clone(),
                            tool: tool_link.to_owned(),
                        });
                    }
                    _ => {
                        joints.push(moving_joint(joint, origin, file)?);
                        stack.push((child, Some(joints.len() - 1), Isometry3::identity()));
                    }
                }
            }
        }
        // Bodies were numbered in the order the walk met them; along one path that is root to tool.
        let Some((Some(last), tool_pose)) = tool else {
            return Err(UrdfError::NoJoints {
                file: file.to_owned(),
                root,
                tool: tool_link.to_owned(),
            });
        };
        debug_assert_eq!(last + 1, joints.len());
        Ok(Self {
            file: file.to_owned(),
            robot_name: robot.name.clone(),
            root_link: root,
            tool_link: tool_link.to_owned(),
            joints,
            tool: tool_pose,
            robot,
        })
    }
}

/// Links by name, the joint above each link, the joints below each link, and the root.
struct Tree<'r> {
    links: HashMap<&'r str, usize>,
    parent_joint: HashMap<&'r str, usize>,
    children: HashMap<&'r str, Vec<usize>>,
    root: &'r str,
}

impl<'r> Tree<'r> {
    fn new(robot: &'r urdf_rs::Robot, file: &str) -> Result<Self, UrdfError> {
        let mut links = HashMap::new();
        for (i, l) in robot.links.iter().enumerate() {
            if links.insert(l.name.as_str(), i).is_some() {
                return Err(UrdfError::DuplicateLink {
                    file: file.to_owned(),
                    link: l.name.clone(),
                });
            }
        }
        let mut names = HashSet::new();
        let mut parent_joint: HashMap<&str, usize> = HashMap::new();
        let mut children: HashMap<&str, Vec<usize>> = HashMap::new();
        for (i, j) in robot.joints.iter().enumerate() {
            if !names.insert(j.name.as_str()) {
                return Err(UrdfError::DuplicateJoint {
                    file: file.to_owned(),
                    joint: j.name.clone(),
                });
            }
            for (role, link) in [("parent", &j.parent.link), ("child", &j.child.link)] {
                if !links.contains_key(link.as_str()) {
                    return Err(UrdfError::MissingLink {
                        file: file.to_owned(),
                        joint: j.name.clone(),
                        role,
                        link: link.clone(),
                    });
                }
            }
            if let Some(&first) = parent_joint.get(j.child.link.as_str()) {
                return Err(UrdfError::TwoParents {
                    file: file.to_owned(),
                    link: j.child.link.clone(),
                    first: robot.joints[first].name.clone(),
                    second: j.name.clone(),
                });
            }
            parent_joint.insert(j.child.link.as_str(), i);
            children.entry(j.parent.link.as_str()).or_default().push(i);
        }
        let roots: Vec<&str> = robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|l| !parent_joint.contains_key(l))
            .collect();
        let root = match roots.as_slice() {
            [] => {
                return Err(UrdfError::NoRoot {
                    file: file.to_owned(),
                });
            }
            [root] => *root,
            _ => {
                return Err(UrdfError::SeveralRoots {
                    file: file.to_owned(),
                    roots: roots.join(", "),
                });
            }
        };
        Ok(Self {
            links,
            parent_joint,
            children,
            root,
        })
    }
}

/// Refuses what neither `k` nor our dynamics handle, for every joint in the file (`k` builds the
/// whole tree, and panics on a mimic whose target is missing).
fn check_joint(joint: &urdf_rs::Joint, file: &str) -> Result<(), UrdfError> {
    use urdf_rs::JointType as T;
    if let Some(m) = &joint.mimic {
        return Err(UrdfError::Mimic {
            file: file.to_owned(),
            joint: joint.name.clone(),
            target: m.joint.clone(),
        });
    }
    let kind = match joint.joint_type {
        T::Revolute | T::Continuous | T::Fixed => return check_origin(joint, file),
        T::Prismatic => "prismatic",
        T::Floating => "floating",
        T::Planar => "planar",
        T::Spherical => "spherical",
    };
    Err(UrdfError::UnsupportedJoint {
        file: file.to_owned(),
        joint: joint.name.clone(),
        kind: kind.to_owned(),
    })
}

fn check_origin(joint: &urdf_rs::Joint, file: &str) -> Result<(), UrdfError> {
    let fields = [
        ("origin xyz", &joint.origin.xyz.0),
        ("origin rpy", &joint.origin.rpy.0),
    ];
    for (field, v) in fields {
        if let Some(&value) = v.iter().find(|x| !x.is_finite()) {
            return Err(UrdfError::InvalidJoint {
                file: file.to_owned(),
                joint: joint.name.clone(),
                field,
                value,
                reason: "must be finite",
            });
        }
    }
    Ok(())
}

fn moving_joint(
    joint: &urdf_rs::Joint,
    origin: Isometry3<f64>,
    file: &str,
) -> Result<JointDescription, UrdfError> {
    let bad = |field, value, reason| UrdfError::InvalidJoint {
        file: file.to_owned(),
        joint: joint.name.clone(),
        field,
        value,
        reason,
    };
    let a = Vector3::from(joint.axis.xyz.0);
    if !a.iter().all(|x| x.is_finite()) || a.norm() < 1e-9 {
        return Err(bad(
            "axis norm",
            a.norm(),
            "the axis must be a finite non-zero vector",
        ));
    }
    let l = &joint.limit;
    let continuous = matches!(joint.joint_type, urdf_rs::JointType::Continuous);
    let (lower, upper) = if continuous {
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        if !(l.lower.is_finite() && l.upper.is_finite()) {
            let (field, value) = if l.lower.is_finite() {
                ("limit upper", l.upper)
            } else {
                ("limit lower", l.lower)
            };
            return Err(bad(field, value, "must be finite"));
        }
        if l.lower >= l.upper {
            return Err(bad("limit lower", l.lower, "must be below limit upper"));
        }
        (l.lower, l.upper)
    };
    if !(l.velocity.is_finite() && l.velocity > 0.0) {
        return Err(bad("limit velocity", l.velocity, "must be positive"));
    }
    if !(l.effort.is_finite() && l.effort > 0.0) {
        return Err(bad("limit effort", l.effort, "must be positive"));
    }
    Ok(JointDescription {
        name: joint.name.clone(),
        child_link: joint.child.link.clone(),
        origin,
        axis: Unit::new_normalize(a),
        limits: JointLimits {
            lower,
            upper,
            velocity: l.velocity,
            effort: l.effort,
        },
        body: Inertial::ZERO,
    })
}

/// The link's inertial in the link frame, after checking it is physical.
fn link_inertial(link: &urdf_rs::Link, file: &str) -> Result<Inertial, UrdfError> {
    let bad = |field, reason: String| UrdfError::InvalidInertial {
        file: file.to_owned(),
        link: link.name.clone(),
        field,
        reason,
    };
    let u = &link.inertial;
    let m = u.mass.value;
    if !(m.is_finite() && m >= 0.0) {
        return Err(bad("mass", format!("{m} is not a non-negative mass")));
    }
    let i = &u.inertia;
    let tensor = Matrix3::new(
        i.ixx, i.ixy, i.ixz, //
        i.ixy, i.iyy, i.iyz, //
        i.ixz, i.iyz, i.izz,
    );
    if !tensor.iter().all(|x| x.is_finite()) {
        return Err(bad("inertia", "has a non-finite entry".to_owned()));
    }
    let origin = pose_of(&u.origin);
    if !origin.translation.vector.iter().all(|x| x.is_finite())
        || !origin.rotation.coords.iter().all(|x| x.is_finite())
    {
        return Err(bad("origin", "must be finite".to_owned()));
    }
    // A physical inertia tensor has principal moments that are non-negative and obey the
    // triangle inequality (each at most the sum of the other two).
    let scale = tensor.abs().max().max(f64::MIN_POSITIVE);
    let tol = 1e-9 * scale;
    let mut p = tensor.symmetric_eigenvalues();
    p.as_mut_slice().sort_by(f64::total_cmp);
    if p[0] < -tol {
        return Err(bad(
            "inertia",
            format!("principal moment {:.6e} is negative", p[0]),
        ));
    }
    if p[2] > p[0] + p[1] + tol {
        return Err(bad(
            "inertia",
            format!(
                "principal moments {:.6e}, {:.6e}, {:.6e} break the triangle inequality",
                p[0], p[1], p[2]
            ),
        ));
    }
    if m == 0.0 && scale > f64::MIN_POSITIVE {
        return Err(bad(
            "inertia",
            "a massless link has non-zero inertia".to_owned(),
        ));
    }
    // The URDF gives the tensor in the inertial frame `origin`; express it in the link frame.
    Ok(Inertial {
        mass: m,
        com: Vector3::zeros(),
        inertia: tensor,
    }
    .transformed(&origin))
}

/// URDF `<origin xyz rpy>`: translation, then fixed-axis roll about x, pitch about y, yaw about z.
pub(crate) fn pose_of(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [roll, pitch, yaw] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}
