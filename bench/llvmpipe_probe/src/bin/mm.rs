// mm WGSL M K N entry:workgroups... ; checks against a CPU product, prints GFLOP/s (best of 8)
use std::time::Instant;
use wgpu::util::DeviceExt;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let src = std::fs::read_to_string(&args[1]).unwrap();
    let (m, k, n): (usize, usize, usize) = (
        args[2].parse().unwrap(),
        args[3].parse().unwrap(),
        args[4].parse().unwrap(),
    );
    let (device, queue) = llvmpipe_probe::device();
    let a: Vec<f32> = (0..m * k)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5)
        .collect();
    let b: Vec<f32> = (0..k * n)
        .map(|i| ((i * 104729) % 1000) as f32 / 1000.0 - 0.5)
        .collect();
    let mut want = vec![0f32; m * n];
    for i in 0..m {
        for kk in 0..k {
            let av = a[i * k + kk];
            for j in 0..n {
                want[i * n + j] += av * b[kk * n + j];
            }
        }
    }
    let ab = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: None,
        contents: bytemuck::cast_slice(&a),
        usage: wgpu::BufferUsages::STORAGE,
    });
    let bb = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: None,
        contents: bytemuck::cast_slice(&b),
        usage: wgpu::BufferUsages::STORAGE,
    });
    let yb = device.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: (m * n * 4) as u64,
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let rb = device.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: (m * n * 4) as u64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: None,
        source: wgpu::ShaderSource::Wgsl(src.into()),
    });
    for e in &args[5..] {
        let parts: Vec<&str> = e.split(':').collect();
        let (name, wgs, sgrows, sgcols): (&str, u32, u32, u32) = (
            parts[0],
            parts[1].parse().unwrap(),
            parts[2].parse().unwrap(),
            parts[3].parse().unwrap(),
        );
        // params: rows, k4, n4, nb (column blocks of the subgroup), total (invocations)
        let nb = ((n as u32) + sgcols - 1) / sgcols;
        let rbk = ((m as u32) + sgrows - 1) / sgrows;
        let total = nb * rbk * 8;
        let wg = 16u32;
        let groups = (total + wg - 1) / wg;
        let _ = wgs;
        let p = [m as u32, (k / 4) as u32, (n / 4) as u32, nb, total, 0, 0, 0];
        let pb = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: None,
            contents: bytemuck::cast_slice(&p),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let pl = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: None,
            layout: None,
            module: &module,
            entry_point: Some(name),
            compilation_options: Default::default(),
            cache: None,
        });
        let bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pl.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: ab.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: bb.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 4,
                    resource: yb.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 5,
                    resource: pb.as_entire_binding(),
                },
            ],
        });
        let mut best = f64::MAX;
        // The first submit includes llvmpipe's compile of the pipeline (it compiles at first
        // dispatch); minus the best run, that is the compile time.
        let mut first = 0.0;
        for it in 0..8 {
            let mut enc = device.create_command_encoder(&Default::default());
            if it == 0 {
                enc.clear_buffer(&yb, 0, None);
            }
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                pass.set_pipeline(&pl);
                pass.set_bind_group(0, &bg, &[]);
                let gx = groups.min(65535);
                let gy = (groups + gx - 1) / gx;
                pass.dispatch_workgroups(gx, gy, 1);
            }
            if it == 0 {
                enc.copy_buffer_to_buffer(&yb, 0, &rb, 0, (m * n * 4) as u64);
            }
            let t = Instant::now();
            queue.submit([enc.finish()]);
            llvmpipe_probe::wait(&device);
            if it > 0 {
                best = best.min(t.elapsed().as_secs_f64());
            } else {
                first = t.elapsed().as_secs_f64();
            }
            if it == 0 {
                rb.slice(..).map_async(wgpu::MapMode::Read, |_| {});
                llvmpipe_probe::wait(&device);
                let got: Vec<f32> =
                    bytemuck::cast_slice(&rb.slice(..).get_mapped_range().unwrap()).to_vec();
                rb.unmap();
                let err = got
                    .iter()
                    .zip(&want)
                    .map(|(g, w)| (g - w).abs())
                    .fold(0f32, f32::max);
                if err > 1e-3 {
                    println!("{name}: WRONG max err {err}");
                }
            }
        }
        println!(
            "{name:14} {m}x{k}x{n} {:8.3} ms {:6.1} GFLOP/s  compile ~{:.2} s",
            best * 1e3,
            2.0 * (m * k * n) as f64 / best / 1e9,
            first - best
        );
    }
}
