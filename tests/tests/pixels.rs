//! Pixel observations: uint8 frames decoded straight into bytes.

use e2e::start;
use protocol::{CreateInstance, DType, ObservationConfig, ObservationMode, Reset, Space, Value};

#[tokio::test]
async fn cart_pole_pixels_42x42() {
    let server = start();
    let client = &server.client;
    let request = CreateInstance::new("CartPole-v1")
        .seed(0)
        .observation(ObservationConfig::pixels(42, 42));
    let instance = client.create_instance(&request).await.unwrap();
    let Space::Box { shape, dtype, .. } = &instance.observation_space else {
        panic!("{:?}", instance.observation_space)
    };
    assert_eq!(
        (shape.as_slice(), *dtype),
        (&[42usize, 42, 3][..], DType::Uint8)
    );
    let id = &instance.instance_id;

    let reset = client.reset(id, &Reset::default()).await.unwrap();
    let frame = reset.observation.as_tensor().unwrap();
    assert_eq!(
        (frame.dtype(), frame.shape()),
        (DType::Uint8, &[42usize, 42, 3][..])
    );
    let first = frame.to_u8();
    assert_eq!(first.len(), 42 * 42 * 3);
    assert!(
        first.iter().any(|&p| p != first[0]),
        "the frame shows something"
    );

    let mut frame = first.clone();
    for _ in 0..8 {
        frame = client
            .step(id, &Value::Int(1))
            .await
            .unwrap()
            .observation
            .into_tensor()
            .unwrap()
            .to_u8();
    }
    assert_ne!(frame, first, "the cart moved");
}

#[tokio::test]
async fn grayscale_and_both_modes() {
    let server = start();
    let client = &server.client;
    let gray = ObservationConfig {
        grayscale: true,
        ..ObservationConfig::pixels(32, 24)
    };
    let instance = client
        .create_instance(&CreateInstance::new("CartPole-v1").observation(gray))
        .await
        .unwrap();
    let frame = client
        .reset(&instance.instance_id, &Reset::seeded(0))
        .await
        .unwrap()
        .observation;
    assert_eq!(frame.as_tensor().unwrap().shape(), &[24, 32]);

    let both = ObservationConfig {
        mode: ObservationMode::Both,
        ..ObservationConfig::pixels(16, 16)
    };
    let instance = client
        .create_instance(&CreateInstance::new("CartPole-v1").observation(both))
        .await
        .unwrap();
    let obs = client
        .reset(&instance.instance_id, &Reset::seeded(0))
        .await
        .unwrap()
        .observation;
    assert_eq!(obs.get("state").unwrap().as_tensor().unwrap().shape(), &[4]);
    assert_eq!(
        obs.get("pixels")
            .unwrap()
            .as_tensor()
            .unwrap()
            .to_u8()
            .len(),
        16 * 16 * 3
    );
}
