//! Malformed `cellflow/Embeddings`: the message cut at every length, every JSON byte changed,
//! and payloads that break an invariant (lengths, dim, non-finite values, norms, empty labels,
//! another schema). Each is a `WireError` from `EmbeddingsMsg::decode`, never a panic, and a
//! payload that decodes satisfies every invariant.

use cellflow_schemas::{EmbeddingsMsg, MessageBuf, Structured, WireError, type_names};
use serde_json::{Value, json};

fn sample() -> EmbeddingsMsg {
    let unit = |a: f32, b: f32| {
        let n = (a * a + b * b).sqrt();
        vec![a / n, b / n, 0.0]
    };
    EmbeddingsMsg {
        model: "all-MiniLM-L6-v2".into(),
        dim: 3,
        labels: vec!["table".into(), "desk".into()],
        vectors: vec![unit(1.0, 0.2), unit(0.8, 0.6)],
    }
}

fn with_json(value: &Value) -> MessageBuf {
    Structured::encode(type_names::EMBEDDINGS, value, 7).unwrap()
}

#[test]
fn a_sample_round_trips() {
    let msg = sample().encode(5).unwrap();
    let back = EmbeddingsMsg::decode(&msg).unwrap();
    assert_eq!(back, sample());
    assert_eq!(back.vector("desk"), Some(&sample().vectors[1][..]));
}

#[test]
fn truncated_and_corrupted_bytes_are_errors_or_valid() {
    let msg = sample().encode(5).unwrap();
    for len in 0..msg.len() {
        let short = MessageBuf::copy_from_slice(&msg.bytes()[..len]);
        assert!(EmbeddingsMsg::decode(&short).is_err(), "a {len} B prefix was accepted");
    }
    for i in 0..msg.len() {
        for flip in [0x01u8, 0x80, 0xff] {
            let mut bytes = msg.bytes().to_vec();
            bytes[i] ^= flip;
            if let Ok(value) = EmbeddingsMsg::decode(&MessageBuf::copy_from_slice(&bytes)) {
                value.check().expect("whatever decodes keeps the invariants");
            }
        }
    }
}

#[test]
fn broken_invariants_are_named() {
    let good = serde_json::to_value(sample()).unwrap();
    let cases: Vec<(&str, Box<dyn Fn(&mut Value)>, &str)> = vec![
        ("one vector short", Box::new(|v| v["vectors"].as_array_mut().unwrap().truncate(1)), "2 labels but 1 vectors"),
        ("dim 0", Box::new(|v| v["dim"] = json!(0)), "dim is 0"),
        ("dim lies", Box::new(|v| v["dim"] = json!(4)), "3 values, dim is 4"),
        ("not unit", Box::new(|v| v["vectors"][0] = json!([1.0, 1.0, 0.0])), "norm"),
        ("empty label", Box::new(|v| v["labels"][1] = json!(" ")), "empty label"),
        ("no model", Box::new(|v| v["model"] = json!("")), "model is empty"),
        ("string value", Box::new(|v| v["vectors"][0][0] = json!("x")), "embeddings"),
        ("negative dim", Box::new(|v| v["dim"] = json!(-3)), "embeddings"),
        ("extra field", Box::new(|v| v["extra"] = json!(1)), "unknown field"),
        ("huge value", Box::new(|v| v["vectors"][0][0] = json!(1e300)), "embeddings"),
    ];
    for (name, edit, needle) in cases {
        let mut value = good.clone();
        edit(&mut value);
        let err = EmbeddingsMsg::decode(&with_json(&value)).expect_err(name);
        assert!(matches!(err, WireError::Invalid { .. }), "{name}: {err:?}");
        assert!(err.to_string().contains(needle) || needle == "embeddings", "{name}: {err}");
    }
    let other = Structured::encode(type_names::TRAJECTORY, &good, 1).unwrap();
    assert!(matches!(EmbeddingsMsg::decode(&other), Err(WireError::WrongKind { .. })));
    let nan = EmbeddingsMsg { vectors: vec![vec![f32::NAN, 0.0, 0.0], sample().vectors[1].clone()], ..sample() };
    assert!(nan.encode(1).is_err(), "the builder refuses what the reader would");
}
