//! The recordings' messages in protobuf, and their schemas as
//! `FileDescriptorSet`s (MCAP schema encoding `protobuf`, message encoding
//! `protobuf`: what Foxglove's own SDK writes).
//!
//! The `foxglove.*` messages are the subset of Foxglove's well-known schemas
//! that etfc fills, declared here with the field numbers of Foxglove's
//! `.proto` files; their schemas are the descriptor sets the Foxglove SDK
//! ships (`foxglove/*.bin`, see `foxglove/README.md`), so Foxglove sees the
//! very schemas it knows. The `etfc.*` schemas are built here from
//! [`prost_types`]; `etfc.FormationError` has one field per drawn agent and is
//! built per recording ([`formation_error_schema`]).
//!
//! The unit tests decode every message with `prost_reflect` against its
//! descriptor set, so a field number declared here that disagrees with the
//! schema fails.

use prost::Message as _;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet};

/// `foxglove.SceneUpdate`'s descriptor set, as the Foxglove SDK ships it.
pub const SCENE_UPDATE_FDS: &[u8] = include_bytes!("foxglove/SceneUpdate.bin");
/// `foxglove.PointCloud`'s descriptor set, as the Foxglove SDK ships it.
pub const POINT_CLOUD_FDS: &[u8] = include_bytes!("foxglove/PointCloud.bin");
/// `foxglove.PoseInFrame`'s descriptor set, as the Foxglove SDK ships it.
pub const POSE_IN_FRAME_FDS: &[u8] = include_bytes!("foxglove/PoseInFrame.bin");

/// `google.protobuf.Timestamp`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct Timestamp {
    /// Seconds.
    #[prost(int64, tag = "1")]
    pub seconds: i64,
    /// Nanoseconds, 0–999,999,999.
    #[prost(int32, tag = "2")]
    pub nanos: i32,
}

impl Timestamp {
    /// `ns` nanoseconds after the epoch (of the recording: t = 0).
    pub fn from_nanos(ns: u64) -> Self {
        Timestamp {
            seconds: (ns / 1_000_000_000) as i64,
            nanos: (ns % 1_000_000_000) as i32,
        }
    }
}

/// `google.protobuf.Duration`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct Duration {
    /// Seconds.
    #[prost(int64, tag = "1")]
    pub seconds: i64,
    /// Nanoseconds.
    #[prost(int32, tag = "2")]
    pub nanos: i32,
}

/// `foxglove.Vector3`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct Vector3 {
    /// x
    #[prost(double, tag = "1")]
    pub x: f64,
    /// y
    #[prost(double, tag = "2")]
    pub y: f64,
    /// z
    #[prost(double, tag = "3")]
    pub z: f64,
}

/// `foxglove.Quaternion`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct Quaternion {
    /// x
    #[prost(double, tag = "1")]
    pub x: f64,
    /// y
    #[prost(double, tag = "2")]
    pub y: f64,
    /// z
    #[prost(double, tag = "3")]
    pub z: f64,
    /// w
    #[prost(double, tag = "4")]
    pub w: f64,
}

/// `foxglove.Pose`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct Pose {
    /// Position.
    #[prost(message, optional, tag = "1")]
    pub position: Option<Vector3>,
    /// Orientation.
    #[prost(message, optional, tag = "2")]
    pub orientation: Option<Quaternion>,
}

impl Pose {
    /// At (x, y, 0), rotated by `phi` about z.
    pub fn planar(x: f64, y: f64, phi: f64) -> Self {
        let (z, w) = if phi == 0.0 {
            (0.0, 1.0)
        } else {
            (0.5 * phi).sin_cos()
        };
        Pose {
            position: Some(Vector3 { x, y, z: 0.0 }),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z,
                w,
            }),
        }
    }
}

/// `foxglove.Color` (RGBA in [0, 1]).
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct Color {
    /// red
    #[prost(double, tag = "1")]
    pub r: f64,
    /// green
    #[prost(double, tag = "2")]
    pub g: f64,
    /// blue
    #[prost(double, tag = "3")]
    pub b: f64,
    /// alpha
    #[prost(double, tag = "4")]
    pub a: f64,
}

/// `foxglove.ArrowPrimitive`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct ArrowPrimitive {
    /// Where it starts and where it points (+x).
    #[prost(message, optional, tag = "1")]
    pub pose: Option<Pose>,
    /// Shaft length.
    #[prost(double, tag = "2")]
    pub shaft_length: f64,
    /// Shaft diameter.
    #[prost(double, tag = "3")]
    pub shaft_diameter: f64,
    /// Head length.
    #[prost(double, tag = "4")]
    pub head_length: f64,
    /// Head diameter.
    #[prost(double, tag = "5")]
    pub head_diameter: f64,
    /// Color.
    #[prost(message, optional, tag = "6")]
    pub color: Option<Color>,
}

/// `foxglove.SpherePrimitive`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct SpherePrimitive {
    /// Center and orientation.
    #[prost(message, optional, tag = "1")]
    pub pose: Option<Pose>,
    /// Diameter along each axis.
    #[prost(message, optional, tag = "2")]
    pub size: Option<Vector3>,
    /// Color.
    #[prost(message, optional, tag = "3")]
    pub color: Option<Color>,
}

/// `foxglove.SceneEntity` (the fields etfc fills).
#[derive(Clone, PartialEq, prost::Message)]
pub struct SceneEntity {
    /// Time of the entity.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// Frame.
    #[prost(string, tag = "2")]
    pub frame_id: String,
    /// Id (a later entity of the same id replaces it).
    #[prost(string, tag = "3")]
    pub id: String,
    /// How long it shows (zero: until replaced).
    #[prost(message, optional, tag = "4")]
    pub lifetime: Option<Duration>,
    /// Whether it moves with its frame.
    #[prost(bool, tag = "5")]
    pub frame_locked: bool,
    /// Arrows.
    #[prost(message, repeated, tag = "7")]
    pub arrows: Vec<ArrowPrimitive>,
    /// Spheres.
    #[prost(message, repeated, tag = "9")]
    pub spheres: Vec<SpherePrimitive>,
}

/// `foxglove.SceneUpdate` (no deletions: every step replaces the entities).
#[derive(Clone, PartialEq, prost::Message)]
pub struct SceneUpdate {
    /// Entities to add or replace.
    #[prost(message, repeated, tag = "2")]
    pub entities: Vec<SceneEntity>,
}

/// `foxglove.PackedElementField`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct PackedElementField {
    /// Field name.
    #[prost(string, tag = "1")]
    pub name: String,
    /// Byte offset in a point.
    #[prost(fixed32, tag = "2")]
    pub offset: u32,
    /// `foxglove.PackedElementField.NumericType`: 1 UINT8, 5 UINT32, 7 FLOAT32.
    #[prost(int32, tag = "3")]
    pub r#type: i32,
}

/// `foxglove.PointCloud` without its `data` (field 6), which
/// [`point_cloud_data_header`] and the raw rows follow.
#[derive(Clone, PartialEq, prost::Message)]
pub struct PointCloudHead {
    /// Time.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// Frame.
    #[prost(string, tag = "2")]
    pub frame_id: String,
    /// Origin of the cloud.
    #[prost(message, optional, tag = "3")]
    pub pose: Option<Pose>,
    /// Bytes per point.
    #[prost(fixed32, tag = "4")]
    pub point_stride: u32,
    /// The fields of a point.
    #[prost(message, repeated, tag = "5")]
    pub fields: Vec<PackedElementField>,
}

/// Appends the key and length of `foxglove.PointCloud.data` (field 6, bytes)
/// for `len` bytes of points, which the caller appends next.
pub fn point_cloud_data_header(len: usize, buf: &mut Vec<u8>) {
    prost::encoding::encode_key(6, prost::encoding::WireType::LengthDelimited, buf);
    prost::encoding::encode_varint(len as u64, buf);
}

/// `foxglove.PoseInFrame`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct PoseInFrame {
    /// Time.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// Frame.
    #[prost(string, tag = "2")]
    pub frame_id: String,
    /// The pose.
    #[prost(message, optional, tag = "3")]
    pub pose: Option<Pose>,
}

/// `etfc.Metrics`: one step of the network.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Metrics {
    /// Step k.
    #[prost(uint32, tag = "1")]
    pub k: u32,
    /// Simulated time t_k, in seconds.
    #[prost(double, tag = "2")]
    pub t: f64,
    /// ‖η_k‖₂ of the network.
    #[prost(double, tag = "3")]
    pub eta_norm: f64,
    /// Messages sent at this step.
    #[prost(uint32, tag = "4")]
    pub messages: u32,
    /// Whether some θ was outside Θ.
    #[prost(bool, tag = "5")]
    pub outside_theta: bool,
}

/// `etfc.TriggerEvents`: the messages κ sent at one step.
#[derive(Clone, PartialEq, prost::Message)]
pub struct TriggerEvents {
    /// `zoh`, `ole` or `cle`.
    #[prost(string, tag = "1")]
    pub estimator: String,
    /// Step k.
    #[prost(uint32, tag = "2")]
    pub k: u32,
    /// Simulated time t_k, in seconds.
    #[prost(double, tag = "3")]
    pub t: f64,
    /// The senders, 1-based, ascending.
    #[prost(uint32, repeated, tag = "4")]
    pub agents: Vec<u32>,
}

/// `etfc.AgentStep`: one step of one agent's trigger.
#[derive(Clone, PartialEq, prost::Message)]
pub struct AgentStep {
    /// Step k.
    #[prost(uint32, tag = "1")]
    pub k: u32,
    /// Simulated time t_k, in seconds.
    #[prost(double, tag = "2")]
    pub t: f64,
    /// Whether it sent a message.
    #[prost(bool, tag = "3")]
    pub sent: bool,
    /// e'e with the post-message estimate.
    #[prost(double, tag = "4")]
    pub error_sq: f64,
    /// η̂'η̂ of the formation error the controller used.
    #[prost(double, tag = "5")]
    pub eta_hat_sq: f64,
    /// Whether its θ was outside Θ.
    #[prost(bool, tag = "6")]
    pub outside_theta: bool,
}

/// The first field number of `a<i>` in `etfc.FormationError` (after `t`,
/// `max`, `mean`).
pub const FIRST_AGENT_FIELD: u32 = 4;

/// Appends `etfc.FormationError`: `t`, `max`, `mean`, then ‖η^i‖₂ of each
/// drawn agent as field [`FIRST_AGENT_FIELD`] + its place among them. Every
/// value is written, zeros included.
pub fn encode_formation_error(t: f64, max: f64, mean: f64, errs: &[f64], buf: &mut Vec<u8>) {
    use prost::encoding::double;
    double::encode(1, &t, buf);
    double::encode(2, &max, buf);
    double::encode(3, &mean, buf);
    for (c, e) in errs.iter().enumerate() {
        double::encode(FIRST_AGENT_FIELD + c as u32, e, buf);
    }
}

fn field(name: &str, number: u32, ty: Type, label: Label) -> FieldDescriptorProto {
    FieldDescriptorProto {
        name: Some(name.into()),
        number: Some(number as i32),
        label: Some(label as i32),
        r#type: Some(ty as i32),
        json_name: Some(name.into()),
        ..Default::default()
    }
}

/// The descriptor set of one proto3 message `etfc.<name>` with `fields`
/// (name, number, type, label), in a file `etfc/<name>.proto`.
fn etfc_schema(name: &str, fields: Vec<FieldDescriptorProto>) -> Vec<u8> {
    let file = FileDescriptorProto {
        name: Some(format!("etfc/{name}.proto")),
        package: Some("etfc".into()),
        message_type: vec![DescriptorProto {
            name: Some(name.into()),
            field: fields,
            ..Default::default()
        }],
        syntax: Some("proto3".into()),
        ..Default::default()
    };
    FileDescriptorSet { file: vec![file] }.encode_to_vec()
}

/// `etfc.Metrics`' descriptor set.
pub fn metrics_schema() -> Vec<u8> {
    let o = Label::Optional;
    etfc_schema(
        "Metrics",
        vec![
            field("k", 1, Type::Uint32, o),
            field("t", 2, Type::Double, o),
            field("eta_norm", 3, Type::Double, o),
            field("messages", 4, Type::Uint32, o),
            field("outside_theta", 5, Type::Bool, o),
        ],
    )
}

/// `etfc.TriggerEvents`' descriptor set.
pub fn events_schema() -> Vec<u8> {
    let o = Label::Optional;
    etfc_schema(
        "TriggerEvents",
        vec![
            field("estimator", 1, Type::String, o),
            field("k", 2, Type::Uint32, o),
            field("t", 3, Type::Double, o),
            field("agents", 4, Type::Uint32, Label::Repeated),
        ],
    )
}

/// `etfc.AgentStep`'s descriptor set.
pub fn agent_step_schema() -> Vec<u8> {
    let o = Label::Optional;
    etfc_schema(
        "AgentStep",
        vec![
            field("k", 1, Type::Uint32, o),
            field("t", 2, Type::Double, o),
            field("sent", 3, Type::Bool, o),
            field("error_sq", 4, Type::Double, o),
            field("eta_hat_sq", 5, Type::Double, o),
            field("outside_theta", 6, Type::Bool, o),
        ],
    )
}

/// `etfc.FormationError`'s descriptor set for the drawn agents `shown`
/// (0-based): `t`, `max`, `mean` and `a<i>` (1-based) per drawn agent.
pub fn formation_error_schema(shown: &[usize]) -> Vec<u8> {
    let o = Label::Optional;
    let mut fields = vec![
        field("t", 1, Type::Double, o),
        field("max", 2, Type::Double, o),
        field("mean", 3, Type::Double, o),
    ];
    for (c, &i) in shown.iter().enumerate() {
        fields.push(field(
            &format!("a{}", i + 1),
            FIRST_AGENT_FIELD + c as u32,
            Type::Double,
            o,
        ));
    }
    etfc_schema("FormationError", fields)
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost_reflect::{DescriptorPool, DynamicMessage, ReflectMessage};

    fn decode(fds: &[u8], name: &str, bytes: &[u8]) -> DynamicMessage {
        let pool = DescriptorPool::decode(fds).expect("a valid descriptor set");
        let desc = pool.get_message_by_name(name).expect(name);
        let m = DynamicMessage::decode(desc, bytes).expect("decodes");
        // Nothing it did not know: every field number declared here is in the schema.
        assert_eq!(m.unknown_fields().count(), 0, "{name}");
        m
    }

    fn f64_at(m: &DynamicMessage, path: &[&str]) -> f64 {
        let mut cur = m.clone();
        for (c, p) in path.iter().enumerate() {
            let v = cur.get_field_by_name(p).expect(p).into_owned();
            if c + 1 == path.len() {
                return v.as_f64().expect("a double");
            }
            cur = v.as_message().expect("a message").clone();
        }
        unreachable!()
    }

    #[test]
    fn scene_matches_foxglove_schema() {
        let pose = Pose::planar(1.5, -2.0, 0.7);
        let color = Some(Color {
            r: 0.1,
            g: 0.2,
            b: 0.3,
            a: 0.4,
        });
        let scene = SceneUpdate {
            entities: vec![SceneEntity {
                timestamp: Some(Timestamp::from_nanos(1_500_000_000)),
                frame_id: "world".into(),
                id: "agents".into(),
                lifetime: Some(Duration::default()),
                frame_locked: true,
                arrows: vec![ArrowPrimitive {
                    pose: Some(pose),
                    shaft_length: 0.3,
                    shaft_diameter: 0.4,
                    head_length: 0.5,
                    head_diameter: 0.6,
                    color,
                }],
                spheres: vec![SpherePrimitive {
                    pose: Some(pose),
                    size: Some(Vector3 {
                        x: 0.7,
                        y: 0.8,
                        z: 0.9,
                    }),
                    color,
                }],
            }],
        };
        let m = decode(
            SCENE_UPDATE_FDS,
            "foxglove.SceneUpdate",
            &scene.encode_to_vec(),
        );
        let ents = m.get_field_by_name("entities").unwrap().into_owned();
        let e = ents.as_list().unwrap()[0].as_message().unwrap().clone();
        assert_eq!(e.get_field_by_name("id").unwrap().as_str(), Some("agents"));
        assert_eq!(
            e.get_field_by_name("frame_locked").unwrap().as_bool(),
            Some(true)
        );
        let ts = e.get_field_by_name("timestamp").unwrap().into_owned();
        let ts = ts.as_message().unwrap();
        assert_eq!(ts.get_field_by_name("seconds").unwrap().as_i64(), Some(1));
        assert_eq!(
            ts.get_field_by_name("nanos").unwrap().as_i32(),
            Some(500_000_000)
        );
        let arrows = e.get_field_by_name("arrows").unwrap().into_owned();
        let a = arrows.as_list().unwrap()[0].as_message().unwrap().clone();
        assert_eq!(f64_at(&a, &["pose", "position", "x"]), 1.5);
        assert_eq!(f64_at(&a, &["pose", "position", "y"]), -2.0);
        assert_eq!(f64_at(&a, &["pose", "orientation", "w"]), (0.35f64).cos());
        for (name, v) in [
            ("shaft_length", 0.3),
            ("shaft_diameter", 0.4),
            ("head_length", 0.5),
            ("head_diameter", 0.6),
        ] {
            assert_eq!(f64_at(&a, &[name]), v, "{name}");
        }
        assert_eq!(f64_at(&a, &["color", "a"]), 0.4);
        let spheres = e.get_field_by_name("spheres").unwrap().into_owned();
        let s = spheres.as_list().unwrap()[0].as_message().unwrap().clone();
        assert_eq!(f64_at(&s, &["size", "z"]), 0.9);
        assert_eq!(f64_at(&s, &["color", "g"]), 0.2);
    }

    #[test]
    fn point_cloud_matches_foxglove_schema() {
        let head = PointCloudHead {
            timestamp: Some(Timestamp::from_nanos(10)),
            frame_id: "world".into(),
            pose: Some(Pose::planar(0.0, 0.0, 0.0)),
            point_stride: 5,
            fields: vec![PackedElementField {
                name: "x".into(),
                offset: 1,
                r#type: 7,
            }],
        };
        let mut b = head.encode_to_vec();
        let data = [1u8, 2, 3, 4, 5, 6, 7, 8, 9, 10];
        point_cloud_data_header(data.len(), &mut b);
        b.extend_from_slice(&data);
        let m = decode(POINT_CLOUD_FDS, "foxglove.PointCloud", &b);
        assert_eq!(
            m.get_field_by_name("point_stride").unwrap().as_u32(),
            Some(5)
        );
        assert_eq!(
            m.get_field_by_name("data")
                .unwrap()
                .as_bytes()
                .map(|b| b.to_vec()),
            Some(data.to_vec())
        );
        let fields = m.get_field_by_name("fields").unwrap().into_owned();
        let f = fields.as_list().unwrap()[0].as_message().unwrap().clone();
        assert_eq!(f.get_field_by_name("offset").unwrap().as_u32(), Some(1));
        // 7 is FLOAT32 in foxglove.PackedElementField.NumericType.
        let ty = f.get_field_by_name("type").unwrap().as_enum_number();
        assert_eq!(ty, Some(7));
        let e = f.descriptor().get_field_by_name("type").unwrap();
        let kind = e.kind();
        let en = kind.as_enum().unwrap();
        assert_eq!(en.get_value(7).unwrap().name(), "FLOAT32");
        assert_eq!(en.get_value(5).unwrap().name(), "UINT32");
        assert_eq!(en.get_value(1).unwrap().name(), "UINT8");
    }

    #[test]
    fn pose_in_frame_matches_foxglove_schema() {
        let p = PoseInFrame {
            timestamp: Some(Timestamp::from_nanos(3_000_000_001)),
            frame_id: "world".into(),
            pose: Some(Pose::planar(4.0, 5.0, 0.0)),
        };
        let m = decode(
            POSE_IN_FRAME_FDS,
            "foxglove.PoseInFrame",
            &p.encode_to_vec(),
        );
        assert_eq!(f64_at(&m, &["pose", "position", "y"]), 5.0);
        assert_eq!(f64_at(&m, &["pose", "orientation", "w"]), 1.0);
        assert_eq!(
            m.get_field_by_name("frame_id").unwrap().as_str(),
            Some("world")
        );
    }

    #[test]
    fn etfc_messages_match_their_schemas() {
        let m = Metrics {
            k: 7,
            t: 0.07,
            eta_norm: 1.25,
            messages: 3,
            outside_theta: true,
        };
        let d = decode(&metrics_schema(), "etfc.Metrics", &m.encode_to_vec());
        assert_eq!(d.get_field_by_name("k").unwrap().as_u32(), Some(7));
        assert_eq!(f64_at(&d, &["t"]), 0.07);
        assert_eq!(f64_at(&d, &["eta_norm"]), 1.25);
        assert_eq!(d.get_field_by_name("messages").unwrap().as_u32(), Some(3));
        assert_eq!(
            d.get_field_by_name("outside_theta").unwrap().as_bool(),
            Some(true)
        );

        let e = TriggerEvents {
            estimator: "ole".into(),
            k: 9,
            t: 0.09,
            agents: vec![1, 5, 300],
        };
        let d = decode(&events_schema(), "etfc.TriggerEvents", &e.encode_to_vec());
        assert_eq!(
            d.get_field_by_name("estimator").unwrap().as_str(),
            Some("ole")
        );
        let agents: Vec<u32> = d
            .get_field_by_name("agents")
            .unwrap()
            .as_list()
            .unwrap()
            .iter()
            .map(|v| v.as_u32().unwrap())
            .collect();
        assert_eq!(agents, [1, 5, 300]);

        let s = AgentStep {
            k: 2,
            t: 0.02,
            sent: true,
            error_sq: 0.5,
            eta_hat_sq: 2.0,
            outside_theta: false,
        };
        let d = decode(&agent_step_schema(), "etfc.AgentStep", &s.encode_to_vec());
        assert_eq!(f64_at(&d, &["error_sq"]), 0.5);
        assert_eq!(f64_at(&d, &["eta_hat_sq"]), 2.0);
        assert_eq!(d.get_field_by_name("sent").unwrap().as_bool(), Some(true));

        let shown = [0, 4, 9];
        let mut b = Vec::new();
        encode_formation_error(0.5, 3.0, 1.0, &[0.0, 3.0, 2.5], &mut b);
        let d = decode(&formation_error_schema(&shown), "etfc.FormationError", &b);
        for (name, v) in [
            ("t", 0.5),
            ("max", 3.0),
            ("mean", 1.0),
            ("a1", 0.0),
            ("a5", 3.0),
            ("a10", 2.5),
        ] {
            assert_eq!(f64_at(&d, &[name]), v, "{name}");
        }
    }
}
