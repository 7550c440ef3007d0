//! RobotGridWorld-v0: exact Q* checked against the env's own transitions.

use e2e::{code, create, f32s, start};
use protocol::{CreateInstance, DType, ProblemCode, Reset, Value};

const GAMMA: f64 = 0.9;

#[tokio::test]
async fn q_star_is_bellman_consistent_along_the_greedy_path() {
    let server = start();
    let client = &server.client;
    let instance = client
        .create_instance(&CreateInstance::new("RobotGridWorld-v0"))
        .await
        .unwrap();
    let id = &instance.instance_id;
    let q_star = client.q_star(id, GAMMA).await.unwrap();

    let &[states, actions] = q_star.q.shape() else {
        panic!("q is not [S, A]: {:?}", q_star.q)
    };
    assert_eq!((actions, q_star.actions.len()), (4, 4));
    assert_eq!(q_star.gamma, GAMMA);
    assert_eq!(
        (
            q_star.q.dtype(),
            q_star.cells.dtype(),
            q_star.observations.dtype()
        ),
        (DType::Float64, DType::Int64, DType::Float32)
    );
    assert_eq!(q_star.observations.shape(), &[states, 2]);
    assert_eq!(q_star.cells.shape(), &[states, 2]);
    assert_eq!(
        q_star.terminal.iter().filter(|&&t| t).count(),
        1,
        "one goal"
    );
    let q = q_star.q.to_f64();
    let observations = q_star.observations.to_f32();
    let state_of = |obs: &[f32]| {
        (0..states)
            .find(|&s| observations[2 * s..2 * s + 2] == *obs)
            .expect("every observation is a listed cell")
    };
    let v = |s: usize| {
        if q_star.terminal[s] {
            0.0
        } else {
            q[s * 4..s * 4 + 4].iter().cloned().fold(f64::MIN, f64::max)
        }
    };

    let mut s = state_of(&f32s(
        &client
            .reset(id, &Reset::seeded(0))
            .await
            .unwrap()
            .observation,
    ));
    let v_start = v(s);
    let mut steps = 0;
    loop {
        let row = &q[s * 4..s * 4 + 4];
        let greedy = (0..4).max_by(|&a, &b| row[a].total_cmp(&row[b])).unwrap();
        let result = client.step(id, &Value::Int(greedy as i64)).await.unwrap();
        steps += 1;
        let next = state_of(&f32s(&result.observation));
        let target = result.reward + GAMMA * v(next);
        assert!(
            (row[greedy] - target).abs() < 1e-6,
            "Q*({s}, {greedy}) = {} but r + gamma V = {target}",
            row[greedy]
        );
        s = next;
        if result.done() {
            assert!(
                result.terminated && q_star.terminal[s],
                "the greedy path ends at the goal"
            );
            break;
        }
    }
    // Reward 1 on entering the goal after `steps` moves: V*(start) = gamma^(steps - 1).
    assert!(
        (v_start - GAMMA.powi(steps - 1)).abs() < 1e-9,
        "V*(start) = {v_start}, {steps} steps"
    );
}

#[tokio::test]
async fn q_star_errors() {
    let server = start();
    let client = &server.client;
    let grid = create(client, CreateInstance::new("RobotGridWorld-v0")).await;
    let err = client.q_star(&grid, 1.0).await.unwrap_err();
    assert_eq!(code(&err), &ProblemCode::InvalidRequest);
    assert_eq!(err.problem_str("field"), Some("gamma"));
    let cart = create(client, CreateInstance::new("CartPole-v1")).await;
    let err = client.q_star(&cart, GAMMA).await.unwrap_err();
    assert_eq!(code(&err), &ProblemCode::NoQStar);
    assert_eq!(err.problem_str("env_id"), Some("CartPole-v1"));
}

#[tokio::test]
async fn episode_kwarg_limit_truncates() {
    let server = start();
    let client = &server.client;
    let request = CreateInstance::new("RobotGridWorld-v0").kwarg("max_episode_steps", 5);
    let instance = client.create_instance(&request).await.unwrap();
    assert_eq!(instance.max_episode_steps, Some(5));
    assert_eq!(instance.kwargs["rows"], 10, "kwargs come back resolved");
    let id = &instance.instance_id;
    client.reset(id, &Reset::default()).await.unwrap();
    for step in 1..=5 {
        // Up from the top row bumps into the edge and stays put.
        let result = client.step(id, &Value::Int(0)).await.unwrap();
        assert_eq!(
            (result.terminated, result.truncated, result.reward),
            (false, step == 5, 0.0)
        );
    }
}
