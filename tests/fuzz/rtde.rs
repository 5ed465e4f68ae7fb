//! The RTDE protocol parser (`operators/robot/src/rtde/`): a byte stream, pushed into a
//! `FrameBuffer` in pieces of arbitrary sizes, split into packets, each decoded as what a
//! controller reads (`ClientMessage`) and what a client reads (`ControllerMessage`). Setup
//! replies become recipes whose data packages are unpacked.
//!
//! Checked besides "no panic": the pieces give the same packets as `split_frame` on the whole
//! stream; a decoded message encodes to a packet that decodes to the same message; a data package
//! that unpacks packs back to the same bytes; variable and register names are looked up.

use arbitrary::{Arbitrary, Unstructured};
use cellflow_robot::rtde::protocol::{
    ClientMessage, ControllerMessage, DEFAULT_MAX_PACKET, FrameBuffer, HEADER_LEN, PacketType, split_frame,
};
use cellflow_robot::rtde::recipe::{Recipe, VarType};
use cellflow_robot::rtde::variables::{Register, input_type, output_type};

use super::Target;
use super::engine::{Rng, kind_of};

pub static TARGET: Target = Target {
    name: "rtde_protocol",
    about: "RTDE byte streams: framing in pieces, both message directions, recipes and data packages",
    seeds,
    dictionary: &[
        "actual_q,actual_qd,target_q",
        "input_double_register_24",
        "output_int_register_0",
        "input_bit_register_64",
        "DOUBLE",
        "VECTOR6D",
        "UINT32",
        "INT32",
        "BOOL",
        "UINT8",
        "NOT_FOUND",
        "IN_USE",
        "timestamp",
        ",",
    ],
    run,
};

#[derive(Arbitrary, Debug)]
struct Packet {
    type_index: u8,
    payload: Payload,
}

#[derive(Arbitrary, Debug)]
enum Payload {
    Bytes(Vec<u8>),
    /// A setup request or reply: a recipe byte or frequency, then comma-separated names.
    Names {
        prefix: Vec<u8>,
        names: Vec<Name>,
    },
    /// A data package: recipe id and values.
    Data {
        recipe: u8,
        values: Vec<u8>,
    },
}

#[derive(Arbitrary, Debug)]
enum Name {
    Known(u8),
    Register { family: u8, number: u16 },
    Text(String),
}

const KNOWN: [&str; 12] = [
    "timestamp",
    "actual_q",
    "actual_qd",
    "target_q",
    "actual_TCP_pose",
    "robot_mode",
    "safety_mode",
    "runtime_state",
    "DOUBLE",
    "VECTOR6D",
    "UINT32",
    "NOT_FOUND",
];

impl Name {
    fn text(&self) -> String {
        match self {
            Name::Known(i) => KNOWN[usize::from(*i) % KNOWN.len()].to_string(),
            Name::Register { family, number } => {
                let prefix = ["input_int", "input_double", "input_bit", "output_int", "output_double", "output_bit"]
                    [usize::from(*family) % 6];
                format!("{prefix}_register_{number}")
            }
            Name::Text(s) => s.clone(),
        }
    }
}

/// The stream's bytes and the piece sizes it arrives in. The first byte picks the piece sizes
/// and the mode: even, the rest is the stream as it is (the seeds); odd, the rest is read by
/// `arbitrary` as packets (well framed, so the decoders see payloads of every shape).
fn stream_of(data: &[u8]) -> (Vec<u8>, Vec<usize>) {
    let Some((&mode, rest)) = data.split_first() else { return (Vec::new(), vec![1]) };
    let mut rng = Rng::new(u64::from(mode));
    let largest = if mode & 2 == 0 { 8 } else { 300 };
    let pieces = (0..16).map(|_| 1 + rng.below(largest)).collect();
    if mode & 1 == 0 {
        return (rest.to_vec(), pieces);
    }
    let packets: Vec<Packet> = Vec::arbitrary_take_rest(Unstructured::new(rest)).unwrap_or_default();
    let mut out = Vec::new();
    for p in packets {
        let ty = PacketType::ALL[usize::from(p.type_index) % PacketType::ALL.len()];
        let payload = match p.payload {
            Payload::Bytes(b) => b,
            Payload::Names { prefix, names } => {
                let mut b = prefix;
                b.extend_from_slice(names.iter().map(Name::text).collect::<Vec<_>>().join(",").as_bytes());
                b
            }
            Payload::Data { recipe, values } => [vec![recipe], values].concat(),
        };
        let size = (HEADER_LEN + payload.len()).min(usize::from(u16::MAX)) as u16;
        out.extend_from_slice(&size.to_be_bytes());
        out.push(ty.byte());
        out.extend_from_slice(&payload[..usize::from(size) - HEADER_LEN]);
    }
    (out, pieces)
}

fn run(data: &[u8]) -> String {
    let (stream, pieces) = stream_of(data);
    let max_packet = DEFAULT_MAX_PACKET;

    // The whole stream at once.
    let mut whole = Vec::new();
    let mut rest = &stream[..];
    let whole_end = loop {
        match split_frame(rest, max_packet) {
            Ok(Some((frame, consumed))) => {
                assert!(consumed >= HEADER_LEN && consumed <= rest.len(), "consumed {consumed} of {}", rest.len());
                assert_eq!(frame.payload.len(), consumed - HEADER_LEN);
                whole.push((frame.type_byte, frame.payload.to_vec()));
                rest = &rest[consumed..];
            }
            Ok(None) => break Ok(()),
            Err(e) => break Err(e),
        }
    };

    // The same stream in pieces.
    let mut buffer = FrameBuffer::new(max_packet);
    let mut pieced = Vec::new();
    let mut at = 0;
    let mut piece = pieces.iter().cycle();
    let pieced_end = 'outer: loop {
        loop {
            match buffer.next_frame() {
                Ok(Some(frame)) => pieced.push(frame),
                Ok(None) => break,
                Err(e) => break 'outer Err(e),
            }
        }
        if at == stream.len() {
            break Ok(());
        }
        let n = piece.next().copied().unwrap_or(stream.len()).min(stream.len() - at);
        buffer.push(&stream[at..at + n]);
        at += n;
    };
    assert_eq!(pieced, whole, "pieces and the whole stream disagree");
    assert_eq!(pieced_end, whole_end);

    let mut outcome = match &whole_end {
        Ok(()) => "framed".to_string(),
        Err(e) => kind_of(e),
    };
    let mut output_recipes: Vec<Recipe> = Vec::new();
    let mut requested: Vec<String> = Vec::new();
    for (type_byte, payload) in &whole {
        match ClientMessage::decode(*type_byte, payload) {
            Ok(m) => {
                let again = reframe(&m.encode());
                assert_eq!(ClientMessage::decode(again.0, &again.1).as_ref(), Ok(&m), "client round trip");
                if let ClientMessage::SetupOutputs { names, .. } | ClientMessage::SetupInputs { names } = &m {
                    for name in names {
                        let _ = (output_type(name), input_type(name), Register::parse(name));
                    }
                    requested = names.clone();
                }
                outcome.push_str(" client-ok");
            }
            Err(e) => outcome.push_str(&format!(" client-{}", kind_of(&e))),
        }
        match ControllerMessage::decode(*type_byte, payload) {
            Ok(m) => {
                let again = reframe(&m.encode());
                assert_eq!(ControllerMessage::decode(again.0, &again.1).as_ref(), Ok(&m), "controller round trip");
                match &m {
                    ControllerMessage::SetupOutputs { recipe, types } => {
                        let types: Option<Vec<VarType>> = types.iter().map(|t| VarType::from_wire_name(t)).collect();
                        if let Some(types) = types {
                            let names = (0..types.len())
                                .map(|i| requested.get(i).cloned().unwrap_or_else(|| format!("v{i}")))
                                .collect();
                            output_recipes.push(Recipe { id: *recipe, names, types });
                        }
                    }
                    ControllerMessage::Data { recipe, values } => {
                        for r in output_recipes.iter().filter(|r| r.id == *recipe) {
                            if let Ok(unpacked) = r.unpack(values) {
                                let packed = r.pack(&unpacked).expect("unpacked values pack");
                                assert_eq!(packed[0], *recipe);
                                assert_eq!(&packed[1..], &values[..], "data round trip");
                                outcome.push_str(" unpacked");
                            }
                        }
                    }
                    _ => {}
                }
                outcome.push_str(" controller-ok");
            }
            Err(e) => outcome.push_str(&format!(" controller-{}", kind_of(&e))),
        }
        // Kinds, not counts: the corpus keeps an input per new combination, not per length.
        if outcome.len() > 200 {
            break;
        }
    }
    outcome
}

/// Splits an encoded packet back into (type byte, payload).
fn reframe(packet: &[u8]) -> (u8, Vec<u8>) {
    let (frame, consumed) = split_frame(packet, usize::from(u16::MAX))
        .expect("an encoded packet frames")
        .expect("an encoded packet is whole");
    assert_eq!(consumed, packet.len());
    (frame.type_byte, frame.payload.to_vec())
}

fn seeds() -> Vec<Vec<u8>> {
    let setup = ClientMessage::SetupOutputs { frequency: 500.0, names: vec!["timestamp".into(), "actual_q".into()] };
    let reply = ControllerMessage::SetupOutputs { recipe: 1, types: vec!["DOUBLE".into(), "VECTOR6D".into()] };
    let mut values = 12.5f64.to_be_bytes().to_vec();
    for q in [0.0f64, -1.57, 1.57, -1.57, -1.57, 0.0] {
        values.extend_from_slice(&q.to_be_bytes());
    }
    let data = ControllerMessage::Data { recipe: 1, values };
    let session: Vec<u8> = [
        ClientMessage::RequestProtocolVersion(2).encode(),
        ControllerMessage::ProtocolVersionAccepted(true).encode(),
        setup.encode(),
        reply.encode(),
        ClientMessage::Start.encode(),
        ControllerMessage::Started(true).encode(),
        data.encode(),
    ]
    .concat();
    // Even first bytes: the stream as it is, in small pieces (0) or larger ones (2).
    vec![[&[0u8][..], &session].concat(), [&[2u8][..], &session].concat(), [&[0u8][..], &setup.encode()].concat()]
}
