use std::time::Instant;
fn main() {
    let kernel_src = llvmpipe_probe::kernel_source(&std::env::args().nth(1).unwrap());
    let entries: Vec<String> = std::env::args().skip(2).collect();
    let (device, queue) = llvmpipe_probe::device();
    let n = 1usize << 20; // vec4s
    let data: Vec<f32> = (0..4 * n).map(|i| (i % 97) as f32 * 0.01).collect();
    use wgpu::util::DeviceExt;
    let a = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: None,
        contents: bytemuck::cast_slice(&data),
        usage: wgpu::BufferUsages::STORAGE,
    });
    let u = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: None,
        contents: bytemuck::cast_slice(&data[..16384]),
        usage: wgpu::BufferUsages::UNIFORM,
    });
    let out = device.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: (n * 16) as u64,
        usage: wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    let tex = device.create_texture_with_data(
        &queue,
        &wgpu::TextureDescriptor {
            label: None,
            size: wgpu::Extent3d {
                width: 1024,
                height: 1024,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba32Float,
            usage: wgpu::TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        },
        wgpu::util::TextureDataOrder::LayerMajor,
        bytemuck::cast_slice(&data),
    );
    let view = tex.create_view(&Default::default());
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: None,
        source: wgpu::ShaderSource::Wgsl(kernel_src.into()),
    });
    for e in &entries {
        let (name, wgs) = e.split_once(':').unwrap();
        let wgs: u32 = wgs.parse().unwrap();
        let pl = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: None,
            layout: None,
            module: &module,
            entry_point: Some(name),
            compilation_options: Default::default(),
            cache: None,
        });
        let bgl = pl.get_bind_group_layout(0);
        // bind only what the entry uses: try the full set, fall back by name convention
        let mut ents = vec![
            wgpu::BindGroupEntry {
                binding: 0,
                resource: a.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: out.as_entire_binding(),
            },
        ];
        if name.contains("ubo") {
            ents.push(wgpu::BindGroupEntry {
                binding: 2,
                resource: u.as_entire_binding(),
            });
        }
        if name.contains("scalar") {
            ents.push(wgpu::BindGroupEntry {
                binding: 4,
                resource: a.as_entire_binding(),
            });
        }
        if false {
            ents.push(wgpu::BindGroupEntry {
                binding: 2,
                resource: u.as_entire_binding(),
            });
        }
        if name.contains("tex") {
            ents.push(wgpu::BindGroupEntry {
                binding: 3,
                resource: wgpu::BindingResource::TextureView(&view),
            });
        }
        if !name.contains("ssbo") {
            ents.remove(0);
        }
        let bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &bgl,
            entries: &ents,
        });
        let mut best = f64::MAX;
        for _ in 0..6 {
            let mut enc = device.create_command_encoder(&Default::default());
            {
                let mut p = enc.begin_compute_pass(&Default::default());
                p.set_pipeline(&pl);
                p.set_bind_group(0, &bg, &[]);
                p.dispatch_workgroups(wgs, 1, 1);
            }
            let t = Instant::now();
            queue.submit([enc.finish()]);
            llvmpipe_probe::wait(&device);
            best = best.min(t.elapsed().as_secs_f64());
        }
        println!("{name:20} {:8.3} ms", best * 1e3);
    }
}
