//! A single CartPole-v1 env: episodes, error codes, determinism, rendering.

use e2e::{code, create, f32s, start};
use protocol::{
    CreateInstance, DType, InstanceStatus, ProblemCode, Reset, Space, Tensor, Value, Vectorization,
};

#[tokio::test]
async fn episode_terminates_then_steps_are_episode_ended() {
    let server = start();
    let client = &server.client;
    let instance = client
        .create_instance(&CreateInstance::new("CartPole-v1").seed(0))
        .await
        .unwrap();
    assert_eq!(
        (instance.num_envs, instance.vectorization),
        (None, Vectorization::None)
    );
    assert_eq!(instance.status, InstanceStatus::NeedsReset);
    assert_eq!(instance.max_episode_steps, Some(500));
    assert_eq!(instance.action_space.n(), Some(2));
    let id = &instance.instance_id;

    let reset = client.reset(id, &Reset::seeded(3)).await.unwrap();
    let obs = reset.observation.as_tensor().unwrap();
    assert_eq!((obs.dtype(), obs.shape()), (DType::Float32, &[4usize][..]));
    assert!(
        obs.to_f32().iter().all(|x| x.abs() <= 0.05),
        "CartPole starts within ±0.05: {obs:?}"
    );

    // Always pushing right tips the pole over well before the time limit.
    let mut steps = 0;
    let last = loop {
        let result = client.step(id, &Value::Int(1)).await.unwrap();
        steps += 1;
        assert_eq!(result.reward, 1.0);
        if result.done() {
            break result;
        }
        assert!(steps < 500, "the pole never fell");
    };
    assert!(last.terminated && !last.truncated, "{last:?}");
    let theta = f32s(&last.observation)[2];
    assert!(
        theta.abs() > 0.2094,
        "terminated because the pole angle passed 12 degrees: {theta}"
    );
    let after = client.instance(id).await.unwrap();
    assert_eq!(
        (after.status, after.episode_steps),
        (InstanceStatus::NeedsReset, steps)
    );

    let err = client.step(id, &Value::Int(0)).await.unwrap_err();
    assert_eq!(code(&err), &ProblemCode::EpisodeEnded);
    assert_eq!(err.problem_str("instance_id"), Some(id.as_str()));
    assert!(matches!(err, protocol::Error::Problem { status: 409, .. }));

    client.reset(id, &Reset::default()).await.unwrap();
    assert_eq!(
        client.instance(id).await.unwrap().status,
        InstanceStatus::Running
    );
    client.step(id, &Value::Int(0)).await.unwrap();
    client.close_instance(id).await.unwrap();
}

#[tokio::test]
async fn invalid_actions_are_rejected_with_field_and_reason() {
    let server = start();
    let client = &server.client;
    let id = create(client, CreateInstance::new("CartPole-v1")).await;

    let err = client.step(&id, &Value::Int(0)).await.unwrap_err();
    assert_eq!(code(&err), &ProblemCode::NotReset);

    client.reset(&id, &Reset::seeded(0)).await.unwrap();
    let err = client.step(&id, &Value::Int(2)).await.unwrap_err();
    assert_eq!(code(&err), &ProblemCode::InvalidAction);
    assert!(matches!(err, protocol::Error::Problem { status: 422, .. }));
    assert_eq!(err.problem_str("field"), Some("action"));
    assert_eq!(err.problem_str("reason"), Some("out_of_bounds"));
    let protocol::Error::Problem { body, .. } = &err else {
        unreachable!()
    };
    let space: Space = serde_json::from_value(body["space"].clone()).unwrap();
    assert_eq!(space.n(), Some(2));

    let err = client
        .step(&id, &Value::Tensor(Tensor::scalar(0.5f32)))
        .await
        .unwrap_err();
    assert_eq!(code(&err), &ProblemCode::InvalidAction);
    assert_eq!(err.problem_str("reason"), Some("wrong_type"));

    // A rejected step changes nothing.
    assert_eq!(client.instance(&id).await.unwrap().episode_steps, 0);
    client.step(&id, &Value::Int(1)).await.unwrap();
    assert_eq!(client.instance(&id).await.unwrap().episode_steps, 1);
}

#[tokio::test]
async fn unknown_instances_envs_and_kwargs() {
    let server = start();
    let client = &server.client;

    let err = client
        .step("0123456789abcdef", &Value::Int(0))
        .await
        .unwrap_err();
    assert_eq!(code(&err), &ProblemCode::UnknownInstance);
    assert_eq!(err.problem_str("instance_id"), Some("0123456789abcdef"));
    assert!(matches!(err, protocol::Error::Problem { status: 404, .. }));

    let id = create(client, CreateInstance::new("CartPole-v1")).await;
    assert!(client
        .instances()
        .await
        .unwrap()
        .iter()
        .any(|i| i.instance_id == id));
    client.close_instance(&id).await.unwrap();
    let err = client.close_instance(&id).await.unwrap_err();
    assert_eq!(code(&err), &ProblemCode::UnknownInstance);
    assert_eq!(
        code(&client.reset(&id, &Reset::default()).await.unwrap_err()),
        &ProblemCode::UnknownInstance
    );

    let err = client
        .create_instance(&CreateInstance::new("NoSuchEnv-v0"))
        .await
        .unwrap_err();
    assert_eq!(code(&err), &ProblemCode::UnknownEnv);
    assert_eq!(err.problem_str("env_id"), Some("NoSuchEnv-v0"));
    assert_eq!(
        code(&client.env("NoSuchEnv-v0").await.unwrap_err()),
        &ProblemCode::UnknownEnv
    );

    let bad_kwarg = CreateInstance::new("CartPole-v1").kwarg("gravity", 3.0);
    let err = client.create_instance(&bad_kwarg).await.unwrap_err();
    assert_eq!(code(&err), &ProblemCode::InvalidKwargs);
    let field = err
        .problem_str("field")
        .expect("invalid_kwargs names the field");
    assert!(field.ends_with("gravity"), "{field}");
}

#[tokio::test]
async fn time_limit_truncates_without_terminating() {
    let server = start();
    let client = &server.client;
    let instance = client
        .create_instance(&CreateInstance::new("Pendulum-v1").seed(1))
        .await
        .unwrap();
    let limit = instance
        .max_episode_steps
        .expect("Pendulum has a time limit");
    let id = &instance.instance_id;
    client.reset(id, &Reset::default()).await.unwrap();
    let zero = Value::Tensor(Tensor::from_slice(&[1], &[0.0f32]).unwrap());
    for step in 1..=limit {
        let result = client.step(id, &zero).await.unwrap();
        assert!(!result.terminated, "Pendulum never terminates");
        assert_eq!(result.truncated, step == limit, "step {step} of {limit}");
    }
    let err = client.step(id, &zero).await.unwrap_err();
    assert_eq!(code(&err), &ProblemCode::EpisodeEnded);
}

async fn trajectory(client: &protocol::Client, seed: u64) -> Vec<(Vec<f32>, f64, bool)> {
    let id = create(client, CreateInstance::new("CartPole-v1").seed(seed)).await;
    let first = client.reset(&id, &Reset::default()).await.unwrap();
    let mut steps = vec![(f32s(&first.observation), 0.0, false)];
    for t in 0..40 {
        // Some fixed, non-trivial pattern of actions.
        let action = Value::Int(((t * 7 + 3) % 5 < 2) as i64);
        let result = client.step(&id, &action).await.unwrap();
        steps.push((f32s(&result.observation), result.reward, result.terminated));
        if result.done() {
            break;
        }
    }
    client.close_instance(&id).await.unwrap();
    steps
}

#[tokio::test]
async fn same_seed_same_trajectory() {
    let server = start();
    let client = &server.client;
    let a = trajectory(client, 11).await;
    let b = trajectory(client, 11).await;
    let c = trajectory(client, 12).await;
    assert!(a.len() > 5);
    assert_eq!(a, b, "bit-identical observations for the same seed");
    assert_ne!(a[0].0, c[0].0, "another seed starts elsewhere");
}

#[tokio::test]
async fn render_gives_an_rgb_frame() {
    let server = start();
    let client = &server.client;
    let id = create(client, CreateInstance::new("CartPole-v1")).await;
    client.reset(&id, &Reset::seeded(0)).await.unwrap();
    let frame = client.render(&id, 0).await.unwrap();
    assert_eq!(frame.dtype(), DType::Uint8);
    let &[h, w, 3] = frame.shape() else {
        panic!("not [H, W, 3]: {frame:?}")
    };
    let pixels = frame.to_u8();
    assert_eq!(pixels.len(), h * w * 3);
    assert!(
        pixels.iter().any(|&p| p != pixels[0]),
        "a drawn frame is not one flat colour"
    );
    let err = client.render(&id, 1).await.unwrap_err();
    assert_eq!(code(&err), &ProblemCode::InvalidRequest);
    assert_eq!(err.problem_str("field"), Some("index"));
}

#[tokio::test]
async fn server_info_and_catalog() {
    let server = start();
    let client = &server.client;
    assert_eq!(client.health().await.unwrap().status, "ok");
    let info = client.info().await.unwrap();
    assert_eq!(
        (info.protocol_version.as_str(), info.auth_required),
        (protocol::PROTOCOL_VERSION, false)
    );
    assert_eq!(info.autoreset_mode, "next_step");
    assert!(info.versions.contains_key("gymnasium"));
    let envs = client.envs().await.unwrap();
    for id in [
        "CartPole-v1",
        "RobotGridWorld-v0",
        "dm_control/reacher/easy",
    ] {
        assert!(envs.iter().any(|e| e.id == id), "{id} is offered");
    }
    let spec = client.env("CartPole-v1").await.unwrap();
    assert_eq!(spec.summary.id, "CartPole-v1");
    assert_eq!(spec.observation_space.shape(), Some(&[4usize][..]));
    let (low, high) = spec.observation_space.bounds_f32().unwrap();
    assert!(
        low[1].is_infinite() && high[3].is_infinite(),
        "unbounded velocities: {low:?} {high:?}"
    );
    assert_eq!(spec.observation_space.flat_dim(), 4);
}
