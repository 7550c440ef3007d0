//! The request and response bodies of PROTOCOL.md, one module per topic.

mod env;
mod episode;
mod instance;
mod q_star;
mod server;

pub use env::{EnvSpec, EnvSummary, KwargSpec, KwargType, Source};
pub use episode::{Info, Reset, ResetResult, Seed, Step, StepResult, VectorStepResult};
pub use instance::{
    CreateInstance, Instance, InstanceStatus, ObservationConfig, ObservationMode, TensorEncoding,
    Vectorization,
};
pub use q_star::QStar;
pub use server::{same_major, Health, Limits, ServerInfo, PROTOCOL_VERSION};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Space, Value};
    use serde_json::json;

    fn cart_pole_spaces() -> (serde_json::Value, serde_json::Value) {
        let inf4 = |s: &str| json!({"dtype": "float32", "shape": [4], "data": [s, s, s, s]});
        (
            json!({"type": "box", "shape": [4], "dtype": "float32", "low": inf4("-inf"), "high": inf4("inf")}),
            json!({"type": "discrete", "n": 2, "start": 0}),
        )
    }

    #[test]
    fn server_info() {
        let info: ServerInfo = serde_json::from_value(json!({
            "protocol_version": "1", "server_version": "0.1.0",
            "versions": {"python": "3.11.7", "numpy": "2.0", "gymnasium": "1.4.0", "mujoco": null, "dm_control": null},
            "limits": {"max_instances": 64, "max_num_envs": 256, "max_body_bytes": 8388608, "idle_timeout_s": 600.0},
            "auth_required": false, "autoreset_mode": "next_step"})).unwrap();
        assert_eq!(info.limits.max_num_envs, 256);
        assert_eq!(info.versions["mujoco"], None);
        assert_eq!(info.versions.keys().next().unwrap(), "python");
    }

    #[test]
    fn env_summary_and_spec() {
        let (obs, act) = cart_pole_spaces();
        let spec: EnvSpec = serde_json::from_value(json!({
            "id": "CartPole-v1", "source": "gymnasium", "description": "pole on a cart",
            "kwargs": {"sutton_barto_reward": {"type": "bool", "default": false, "description": "..."},
                       "size": {"type": "int", "default": 5, "description": "...", "minimum": 2, "maximum": 20},
                       "walls": {"type": "cells", "default": [[1, 2]], "description": "...", "choices": null}},
            "supports_pixels": true, "has_q_star": false,
            "observation_space": obs, "action_space": act,
            "max_episode_steps": 500, "reward_range": ["-inf", "inf"]})).unwrap();
        assert_eq!(spec.summary.source, Source::Gymnasium);
        assert_eq!(spec.summary.kwargs["size"].maximum, Some(20.0));
        assert_eq!(spec.summary.kwargs["walls"].kind, KwargType::Cells);
        assert_eq!(spec.reward_range, (f64::NEG_INFINITY, f64::INFINITY));
        assert_eq!(spec.action_space.n(), Some(2));
        let back = serde_json::to_value(&spec).unwrap();
        assert_eq!(back["reward_range"], json!(["-inf", "inf"]));
        assert_eq!(back["id"], "CartPole-v1");

        let summary: EnvSummary = serde_json::from_value(json!({"id": "dm_control/reacher/easy",
            "source": "dm_control", "description": "", "kwargs": {}, "supports_pixels": true,
            "has_q_star": false}))
        .unwrap();
        assert_eq!(summary.source, Source::DmControl);
    }

    #[test]
    fn a_source_of_another_server_is_other() {
        let summary: EnvSummary = serde_json::from_value(json!({"id": "Foo-v0",
            "source": "rust", "description": "", "kwargs": {}, "supports_pixels": false,
            "has_q_star": false}))
        .unwrap();
        assert_eq!(summary.source, Source::Other("rust".into()));
    }

    #[test]
    fn create_instance_sends_only_what_is_set() {
        let minimal = serde_json::to_value(CreateInstance::new("CartPole-v1")).unwrap();
        assert_eq!(
            minimal,
            json!({"env_id": "CartPole-v1", "vectorization": "auto", "tensor_encoding": "auto",
            "observation": {"mode": "state", "width": 84, "height": 84, "grayscale": false,
                            "frame_stack": 1, "flatten": false}})
        );
        let full = CreateInstance::new("RobotGridWorld-v0")
            .seed(42)
            .num_envs(8)
            .kwarg("size", 6)
            .vectorization(Vectorization::Sync)
            .observation(ObservationConfig::pixels(64, 48))
            .tensor_encoding(TensorEncoding::Base64);
        let v = serde_json::to_value(&full).unwrap();
        assert_eq!(
            (
                v["seed"].clone(),
                v["num_envs"].clone(),
                v["kwargs"].clone()
            ),
            (json!(42), json!(8), json!({"size": 6}))
        );
        assert_eq!(
            (
                v["observation"]["mode"].clone(),
                v["observation"]["height"].clone()
            ),
            (json!("pixels"), json!(48))
        );
        assert_eq!(v["tensor_encoding"], "base64");
        assert_eq!(serde_json::from_value::<CreateInstance>(v).unwrap(), full);
        let defaults: CreateInstance =
            serde_json::from_value(json!({"env_id": "X", "observation": {"mode": "both"}}))
                .unwrap();
        assert_eq!(defaults.observation.width, 84);
    }

    #[test]
    fn instance() {
        let (obs, act) = cart_pole_spaces();
        let inst: Instance = serde_json::from_value(json!({
            "instance_id": "3f9c2a7d1b0e4c55", "env_id": "CartPole-v1", "kwargs": {},
            "num_envs": null, "vectorization": "none", "observation_space": obs, "action_space": act,
            "max_episode_steps": 500, "reward_range": ["-inf", "inf"], "status": "needs_reset",
            "episode_steps": 0, "created_at": 1765600000.0, "last_used_at": 1765600000.0,
            "idle_timeout_s": 600.0, "autoreset_mode": "next_step"})).unwrap();
        assert_eq!(inst.vectorization, Vectorization::None);
        assert_eq!(inst.status, InstanceStatus::NeedsReset);
        assert_eq!(inst.num_envs, None);
        assert!(matches!(inst.observation_space, Space::Box { .. }));
    }

    #[test]
    fn reset_bodies() {
        assert_eq!(serde_json::to_value(Reset::default()).unwrap(), json!({}));
        assert_eq!(
            serde_json::to_value(Reset::seeded(7)).unwrap(),
            json!({"seed": 7})
        );
        let per_copy = Reset {
            seed: Some(Seed::PerCopy(vec![Some(1), None])),
            options: Some(json!({"x": 1})),
        };
        assert_eq!(
            serde_json::to_value(per_copy).unwrap(),
            json!({"seed": [1, null], "options": {"x": 1}})
        );
    }

    #[test]
    fn single_and_vector_step_results() {
        let action = Value::Int(1);
        assert_eq!(
            serde_json::to_value(Step { action: &action }).unwrap(),
            json!({"action": 1})
        );
        let single: StepResult = serde_json::from_value(json!({
            "observation": {"dtype": "float32", "shape": [4], "data": [0.1, 0.2, 0.3, 0.4]},
            "reward": 1.0, "terminated": false, "truncated": true, "info": {"k": 1}}))
        .unwrap();
        assert!(single.done());
        assert_eq!(single.info["k"], 1);
        let vector: VectorStepResult = serde_json::from_value(json!({
            "observation": {"dtype": "float32", "shape": [2, 1], "data": [0.0, 1.0]},
            "reward": {"dtype": "float64", "shape": [2], "data": [1.0, 0.0]},
            "terminated": [true, false], "truncated": [false, false], "autoreset": [false, true], "info": {}})).unwrap();
        assert_eq!(vector.reward, vec![1.0, 0.0]);
        assert_eq!(vector.autoreset, vec![false, true]);
        assert!(
            serde_json::from_value::<StepResult>(json!({"observation": 0,
            "reward": {"dtype": "float64", "shape": [1], "data": [1.0]},
            "terminated": [true], "truncated": [false], "autoreset": [false]}))
            .is_err()
        );
    }

    #[test]
    fn q_star() {
        let q: QStar = serde_json::from_value(
            json!({"gamma": 0.9, "actions": ["up", "down", "left", "right"],
            "observations": {"dtype": "float32", "shape": [2, 2], "data": [0, 0, 0, 1]},
            "q": {"dtype": "float64", "shape": [2, 4], "data": [1, 2, 3, 4, 0, 0, 0, 0]},
            "cells": {"dtype": "int64", "shape": [2, 2], "data": [0, 0, 0, 1]},
            "terminal": [false, true]}),
        )
        .unwrap();
        assert_eq!(q.q.shape(), &[2, 4]);
        assert_eq!(q.q.to_f64()[3], 4.0);
    }
}
