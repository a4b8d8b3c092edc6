// The pinhole camera of depth renders, shared by every rasterizer.
// Keep in sync with `CameraParams` in src/camera.rs (96 bytes).
struct Camera {
    eye: vec4<f32>,
    right: vec4<f32>,
    down: vec4<f32>,
    forward: vec4<f32>,
    focal: f32,
    cx: f32,
    cy: f32,
    near: f32,
    far: f32,
    width: u32,
    height: u32,
    point_size: u32,
}
