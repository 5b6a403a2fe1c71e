//! The GPU device context, below every pass: the headless device and its error sink, what
//! a pass allocates ([`Resource`]) and the [`Alloc`] that creates it from its declaration,
//! readback, and the small texture helpers. Nothing here knows a pass or the scene.
//!
//! Resources are plain (nothing filtered), so any Vulkan/Metal/DX12 driver and lavapipe
//! behave alike.

use std::sync::{Arc, Mutex};

pub const RAIN_WGSL: &str = include_str!("../../shaders/rain.wgsl");

#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error(
        "no GPU adapter ({0}). Render with `--device cpu`, or install a Vulkan driver \
         (e.g. `apt-get install mesa-vulkan-drivers libvulkan1` for the lavapipe CPU driver)"
    )]
    NoAdapter(String),
    #[error("the GPU refused the device: {0}. Render with `--device cpu`")]
    Device(String),
    #[error("the GPU cannot hold this scene: {0}. Render with `--device cpu`")]
    Limits(String),
    #[error("GPU error: {0}")]
    Validation(String),
    #[error("cannot read the frame back from the GPU: {0}")]
    Readback(String),
}

/// What a resource is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ResourceKind {
    Pipeline,
    Texture,
    Buffer,
}

/// One allocation a pass makes on the GPU (the CPU twin allocates the same sizes on the
/// host, per frame). `grows`: sized by the draw list, so `bytes` is its starting size.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Resource {
    pub kind: ResourceKind,
    pub label: String,
    pub bytes: u64,
    pub grows: bool,
}

impl Resource {
    pub fn new(kind: ResourceKind, label: impl Into<String>, bytes: u64) -> Resource {
        Resource {
            kind,
            label: label.into(),
            bytes,
            grows: false,
        }
    }

    pub fn pipeline(label: impl Into<String>) -> Resource {
        Resource::new(ResourceKind::Pipeline, label, 0)
    }

    pub fn buffer(label: impl Into<String>, bytes: u64) -> Resource {
        Resource::new(ResourceKind::Buffer, label, bytes)
    }

    pub fn texture(label: impl Into<String>, bytes: u64) -> Resource {
        Resource::new(ResourceKind::Texture, label, bytes)
    }

    /// A buffer sized by the draw list, starting at `bytes`.
    pub fn growing(label: impl Into<String>, bytes: u64) -> Resource {
        Resource {
            grows: true,
            ..Resource::buffer(label, bytes)
        }
    }
}

/// The headless device, its queue, the adapter in words and the sink of its validation
/// errors.
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    adapter: String,
    errors: Arc<Mutex<Vec<String>>>,
}

/// Gives the process a private runtime folder when it has none (`XDG_RUNTIME_DIR` unset or
/// empty), before the Vulkan loader starts. Mesa's device-selection layer (an implicit
/// layer of every Mesa driver, lavapipe included) asks the Wayland client library for a
/// display while the loader enumerates devices, and without that variable the library
/// prints "error: XDG_RUNTIME_DIR is invalid or not set in the environment." on stderr: a
/// remark, not a failure, that reads like one of rainbake's errors. In an empty private
/// folder (`$TMPDIR/rainbake-runtime-<uid>`, mode 0700 as the XDG base-directory
/// specification asks) the lookup finds no display, as before, and says nothing. A folder
/// of that name that is not ours alone is left alone, and so is the environment.
///
/// # Safety
///
/// It changes the environment, so no other thread may run (call it at the start of a
/// program, as the `rainbake` binary does before a GPU render).
pub unsafe fn provide_runtime_dir() {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt};
    if std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|v| !v.is_empty()) {
        return;
    }
    // SAFETY: getuid cannot fail and touches no memory.
    let uid = unsafe { libc::getuid() };
    let dir = std::env::temp_dir().join(format!("rainbake-runtime-{uid}"));
    let _ = std::fs::DirBuilder::new().mode(0o700).create(&dir);
    match std::fs::symlink_metadata(&dir) {
        Ok(m) if m.is_dir() && m.uid() == uid && m.mode() & 0o777 == 0o700 => {
            // SAFETY: the caller guarantees that no other thread runs.
            unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) }
        }
        _ => {}
    }
}

impl Gpu {
    /// Opens the first high-performance adapter (any backend, lavapipe included) with the
    /// adapter's own storage-buffer and texture-size limits.
    pub fn open() -> Result<Gpu, GpuError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            ..Default::default()
        }))
        .map_err(|e| GpuError::NoAdapter(e.to_string()))?;
        let info = adapter.get_info();
        let alimits = adapter.limits();
        let mut limits = wgpu::Limits::downlevel_defaults().using_resolution(alimits.clone());
        limits.max_storage_buffer_binding_size = alimits.max_storage_buffer_binding_size;
        limits.max_buffer_size = alimits.max_buffer_size;
        limits.max_storage_buffers_per_shader_stage = 4;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("rainbake"),
            required_features: wgpu::Features::empty(),
            required_limits: limits,
            ..Default::default()
        }))
        .map_err(|e| GpuError::Device(e.to_string()))?;
        let errors = Arc::new(Mutex::new(Vec::new()));
        {
            let errors = errors.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                if let Ok(mut v) = errors.lock() {
                    v.push(e.to_string());
                }
            }));
        }
        Ok(Gpu {
            device,
            queue,
            adapter: format!("{} ({:?}, {})", info.name, info.backend, info.driver),
            errors,
        })
    }

    /// The adapter in words (name, backend, driver).
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    /// `Limits` unless `want` ≤ `have`: "`what` needs `want`, the adapter allows `have`".
    pub fn need(what: &str, have: u64, want: u64) -> Result<(), GpuError> {
        if want > have {
            Err(GpuError::Limits(format!(
                "{what} needs {want}, the adapter allows {have}"
            )))
        } else {
            Ok(())
        }
    }

    /// Waits for the submitted work and reports the validation errors it raised.
    pub fn check(&self) -> Result<(), GpuError> {
        let _ = self.device.poll(wgpu::PollType::wait_indefinitely());
        let mut e = self
            .errors
            .lock()
            .map_err(|_| GpuError::Validation("poisoned".into()))?;
        if e.is_empty() {
            Ok(())
        } else {
            Err(GpuError::Validation(std::mem::take(&mut *e).join("; ")))
        }
    }
}

/// Creates a pass's GPU objects from the resources it declared (its plan entry), and
/// records what it created: a resource is sized by its declaration alone, so the plan and
/// the allocation cannot drift apart; creating one that was not declared is an error.
pub struct Alloc<'a> {
    gpu: &'a Gpu,
    declared: &'a [Resource],
    made: Vec<Resource>,
}

impl<'a> Alloc<'a> {
    pub fn new(gpu: &'a Gpu, declared: &'a [Resource]) -> Alloc<'a> {
        Alloc {
            gpu,
            declared,
            made: Vec::new(),
        }
    }

    pub fn gpu(&self) -> &'a Gpu {
        self.gpu
    }

    fn declared(&self, kind: ResourceKind, label: &str) -> Result<&'a Resource, GpuError> {
        self.declared
            .iter()
            .find(|r| r.kind == kind && r.label == label)
            .ok_or_else(|| GpuError::Validation(format!("{label}: not in the pass's plan")))
    }

    fn record(&mut self, r: &Resource, bytes: u64) {
        self.made.push(Resource { bytes, ..r.clone() });
    }

    /// A declared pipeline, built by `make`.
    pub fn pipeline<T>(&mut self, label: &str, make: impl FnOnce() -> T) -> Result<T, GpuError> {
        let r = self.declared(ResourceKind::Pipeline, label)?;
        self.record(r, 0);
        Ok(make())
    }

    /// A declared buffer, of its declared size.
    pub fn buffer(
        &mut self,
        label: &str,
        usage: wgpu::BufferUsages,
    ) -> Result<wgpu::Buffer, GpuError> {
        let r = self.declared(ResourceKind::Buffer, label)?;
        let b = self.gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: r.bytes,
            usage,
            mapped_at_creation: false,
        });
        self.record(r, b.size());
        Ok(b)
    }

    /// A declared buffer holding `contents`, which must be its declared size.
    pub fn buffer_init(
        &mut self,
        label: &str,
        usage: wgpu::BufferUsages,
        contents: &[u8],
    ) -> Result<wgpu::Buffer, GpuError> {
        use wgpu::util::DeviceExt;
        let r = self.declared(ResourceKind::Buffer, label)?;
        if contents.len() as u64 != r.bytes {
            return Err(GpuError::Validation(format!(
                "{label}: {} B of contents for a {} B buffer",
                contents.len(),
                r.bytes
            )));
        }
        let b = self
            .gpu
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            });
        self.record(r, b.size());
        Ok(b)
    }

    /// A declared texture of `w` × `h` texels of `format`, which must come to its declared
    /// size.
    pub fn texture(
        &mut self,
        label: &str,
        [w, h]: [u32; 2],
        format: wgpu::TextureFormat,
        usage: wgpu::TextureUsages,
    ) -> Result<wgpu::Texture, GpuError> {
        let r = self.declared(ResourceKind::Texture, label)?;
        let t = texture(&self.gpu.device, label, w, h, format, usage);
        let bytes = texture_bytes(&t);
        if bytes != r.bytes {
            return Err(GpuError::Validation(format!(
                "{label}: a {w}×{h} texture of {bytes} B for {} B declared",
                r.bytes
            )));
        }
        self.record(r, bytes);
        Ok(t)
    }

    /// What was created, in order.
    pub fn made(self) -> Vec<Resource> {
        self.made
    }
}

/// Bytes of a texture's one mip level.
pub fn texture_bytes(t: &wgpu::Texture) -> u64 {
    let s = t.size();
    let bpp = t.format().block_copy_size(None).unwrap_or(0) as u64;
    s.width as u64 * s.height as u64 * bpp
}

pub fn texture(
    device: &wgpu::Device,
    label: &str,
    w: u32,
    h: u32,
    format: wgpu::TextureFormat,
    usage: wgpu::TextureUsages,
) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
    })
}

/// Writes a whole texture's texels (`bpp` bytes each, rows unpadded).
pub fn write_tex(queue: &wgpu::Queue, tex: &wgpu::Texture, bytes: &[u8], bpp: u32) {
    let size = tex.size();
    queue.write_texture(
        wgpu::TexelCopyTextureInfo {
            texture: tex,
            mip_level: 0,
            origin: wgpu::Origin3d::ZERO,
            aspect: wgpu::TextureAspect::All,
        },
        bytes,
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(size.width * bpp),
            rows_per_image: Some(size.height),
        },
        size,
    );
}

/// Maps `buffer` for reading once the work already submitted is done, waits for it, and
/// hands its bytes to `read` before unmapping (the rain layer's and the plate passes'
/// readback).
pub fn read_buffer<T>(
    device: &wgpu::Device,
    buffer: &wgpu::Buffer,
    read: impl FnOnce(&[u8]) -> T,
) -> Result<T, GpuError> {
    let slice = buffer.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    let _ = device.poll(wgpu::PollType::wait_indefinitely());
    rx.recv()
        .map_err(|e| GpuError::Readback(e.to_string()))?
        .map_err(|e| GpuError::Readback(e.to_string()))?;
    let out = {
        let data = slice
            .get_mapped_range()
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        read(&data)
    };
    buffer.unmap();
    Ok(out)
}

/// IEEE binary16 → f32 (the render target's texels).
pub fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h as u32) & 0x8000) << 16;
    let exp = ((h >> 10) & 0x1f) as u32;
    let man = (h & 0x3ff) as u32;
    let bits = match exp {
        0 if man == 0 => sign,
        0 => {
            // Subnormal: value = man · 2^−24.
            let v = man as f32 * (1.0 / 16_777_216.0);
            return if sign != 0 { -v } else { v };
        }
        31 => sign | 0x7f80_0000 | (man << 13),
        e => sign | ((e + 112) << 23) | (man << 13),
    };
    f32::from_bits(bits)
}

#[cfg(test)]
mod tests {
    use super::f16_to_f32;

    #[test]
    fn half_floats_decode() {
        // Bit patterns from the IEEE 754 binary16 table.
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x3555), 0.333_251_95);
        assert_eq!(f16_to_f32(0x7bff), 65504.0);
        assert_eq!(f16_to_f32(0x0001), 5.960_464_5e-8);
        assert_eq!(f16_to_f32(0x0000), 0.0);
        assert!(f16_to_f32(0x7c00).is_infinite());
    }
}

/// The labels of one stroke set's resources (the rain's own, or a layer pass's): the
/// stroke pipeline draws any set, each allocated under its own names.
#[derive(Clone, Copy, Debug)]
pub struct StrokeLabels {
    pub params: &'static str,
    pub atlas: &'static str,
    pub instances: &'static str,
    pub colours: &'static str,
}
