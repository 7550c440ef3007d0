//! dm_control/reacher/easy: a dict observation space and time-limit truncation.

use e2e::start;
use protocol::{CreateInstance, DType, Reset, Space, Tensor, Value};

#[tokio::test]
async fn reacher_dict_observations_and_truncation() {
    let server = start();
    let client = &server.client;
    let spec = client.env("dm_control/reacher/easy").await.unwrap();
    assert_eq!(spec.max_episode_steps, Some(1000));
    let Space::Dict { spaces } = &spec.observation_space else {
        panic!("{:?}", spec.observation_space)
    };
    assert_eq!(
        spaces.keys().collect::<Vec<_>>(),
        ["position", "to_target", "velocity"],
        "dm_control's order"
    );

    // 0.5 s of simulated time at the 0.02 s control step.
    let request = CreateInstance::new("dm_control/reacher/easy")
        .seed(0)
        .kwarg("time_limit", 0.5);
    let instance = client.create_instance(&request).await.unwrap();
    assert_eq!(instance.max_episode_steps, Some(25));
    assert_eq!(instance.observation_space, spec.observation_space);
    let id = &instance.instance_id;

    let reset = client.reset(id, &Reset::default()).await.unwrap();
    let decoded = Value::decode(
        &serde_json::to_value(&reset.observation).unwrap(),
        &instance.observation_space,
    )
    .unwrap();
    assert_eq!(decoded, reset.observation);
    let Value::Dict(entries) = &reset.observation else {
        panic!("{:?}", reset.observation)
    };
    assert_eq!(
        entries.keys().collect::<Vec<_>>(),
        ["position", "to_target", "velocity"]
    );
    for (key, value) in entries {
        let tensor = value.as_tensor().unwrap();
        assert_eq!(Some(tensor.shape()), spaces[key].shape(), "{key}");
        assert_eq!(tensor.dtype(), DType::Float64);
    }

    let Space::Box {
        shape,
        dtype: DType::Float32,
        ..
    } = &instance.action_space
    else {
        panic!("{:?}", instance.action_space)
    };
    let action = Value::Tensor(Tensor::from_slice(shape, &[0.3f32, -0.3]).unwrap());
    let mut last = None;
    for step in 1..=25 {
        let result = client.step(id, &action).await.unwrap();
        assert!(!result.terminated, "reacher only ends by its time limit");
        assert_eq!(result.truncated, step == 25, "step {step}");
        assert!(result.info["discount"].as_f64().unwrap() > 0.0);
        last = Some(result);
    }
    let last = last.unwrap();
    assert_ne!(last.observation, reset.observation, "the arm moved");
}
