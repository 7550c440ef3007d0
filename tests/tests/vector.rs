//! A vector instance of CartPole-v1: batched values, seeding and next-step autoreset.

use e2e::{f32s, start};
use protocol::{CreateInstance, DType, InstanceStatus, Reset, Seed, Tensor, Value, Vectorization};

const N: usize = 8;

#[tokio::test]
async fn autoreset_follows_next_step_mode() {
    let server = start();
    let client = &server.client;
    let instance = client
        .create_instance(&CreateInstance::new("CartPole-v1").num_envs(N))
        .await
        .unwrap();
    assert_eq!(
        (instance.num_envs, instance.vectorization),
        (Some(N), Vectorization::Sync)
    );
    let obs_space = instance.observation_space.batch(N).unwrap();
    let id = &instance.instance_id;

    let reset = client.reset(id, &Reset::seeded(0)).await.unwrap();
    let obs = reset.observation.as_tensor().unwrap();
    assert_eq!(
        (obs.dtype(), obs.shape()),
        (DType::Float32, obs_space.shape().unwrap())
    );
    assert_eq!(
        client.instance(id).await.unwrap().status,
        InstanceStatus::Running
    );

    // Copies push right or left by parity, so episodes end every ten-odd steps.
    let actions: Vec<i64> = (0..N as i64).map(|i| i % 2).collect();
    let action = Value::Tensor(Tensor::from_slice(&[N], &actions).unwrap());
    let mut ended_before = [false; N];
    let (mut endings, mut autoresets) = (0, 0);
    for step in 0..60 {
        let result = client.step_vector(id, &action).await.unwrap();
        assert_eq!(f32s(&result.observation).len(), N * 4);
        assert_eq!(
            (
                result.reward.len(),
                result.terminated.len(),
                result.truncated.len()
            ),
            (N, N, N)
        );
        for (i, ended) in ended_before.iter_mut().enumerate() {
            assert_eq!(
                result.autoreset[i], *ended,
                "step {step}, copy {i}: autoreset follows an end"
            );
            if result.autoreset[i] {
                autoresets += 1;
                assert_eq!(result.reward[i], 0.0, "an autoreset step has no reward");
                assert!(!result.terminated[i] && !result.truncated[i]);
                let first = &f32s(&result.observation)[4 * i..4 * i + 4];
                assert!(
                    first.iter().all(|x| x.abs() <= 0.05),
                    "copy {i} restarted: {first:?}"
                );
            } else {
                assert_eq!(result.reward[i], 1.0);
            }
            *ended = result.terminated[i] || result.truncated[i];
            endings += *ended as usize;
        }
    }
    assert!(
        endings >= N && autoresets >= N,
        "every copy ended and restarted ({endings}, {autoresets})"
    );
}

#[tokio::test]
async fn integer_seed_seeds_copy_i_with_seed_plus_i() {
    let server = start();
    let client = &server.client;
    let vector = client
        .create_instance(&CreateInstance::new("CartPole-v1").num_envs(3))
        .await
        .unwrap();
    let batch = client
        .reset(&vector.instance_id, &Reset::seeded(20))
        .await
        .unwrap();
    let batch = f32s(&batch.observation);
    let single = client
        .create_instance(&CreateInstance::new("CartPole-v1"))
        .await
        .unwrap();
    for i in 0..3 {
        let alone = client
            .reset(&single.instance_id, &Reset::seeded(20 + i as u64))
            .await
            .unwrap();
        assert_eq!(
            f32s(&alone.observation),
            batch[4 * i..4 * i + 4],
            "copy {i}"
        );
    }
    let per_copy = Reset {
        seed: Some(Seed::PerCopy(vec![Some(22), None, Some(20)])),
        options: None,
    };
    let mixed = f32s(
        &client
            .reset(&vector.instance_id, &per_copy)
            .await
            .unwrap()
            .observation,
    );
    assert_eq!(mixed[..4], batch[8..12]);
    assert_eq!(mixed[8..12], batch[..4]);
}
