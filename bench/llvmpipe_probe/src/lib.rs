//! What both probe binaries share: the adapter's device with subgroups, and the kernel files'
//! one piece of syntax beyond WGSL.

/// The default adapter's device and queue, with SUBGROUP and the adapter's own limits.
pub fn device() -> (wgpu::Device, wgpu::Queue) {
    let inst = wgpu::Instance::default();
    let adapter =
        pollster::block_on(inst.request_adapter(&wgpu::RequestAdapterOptions::default())).unwrap();
    pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: None,
        required_features: wgpu::Features::SUBGROUP,
        required_limits: adapter.limits(),
        experimental_features: wgpu::ExperimentalFeatures::disabled(),
        memory_hints: wgpu::MemoryHints::Performance,
        trace: wgpu::Trace::Off,
    }))
    .unwrap()
}

/// Waits until the device has run everything submitted.
pub fn wait(device: &wgpu::Device) {
    device
        .poll(wgpu::PollType::Wait {
            submission_index: None,
            timeout: None,
        })
        .unwrap();
}

/// A kernel file with its `//@repeat N: LINE` lines unrolled: N copies of LINE with `{i}`
/// replaced by 0 .. N - 1 and `{i8}` by i % 8 (the probes time unrolled code, and 256 written-out
/// copies of a line would be 256 places to keep in step).
pub fn kernel_source(path: &str) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let mut out = Vec::new();
    for line in text.split('\n') {
        let trimmed = line.trim_start();
        let indent = &line[..line.len() - trimmed.len()];
        let repeat = trimmed
            .strip_prefix("//@repeat ")
            .and_then(|r| r.split_once(": "));
        match repeat {
            Some((n, body)) => {
                for i in 0..n.parse::<usize>().unwrap() {
                    let l = body
                        .replace("{i}", &i.to_string())
                        .replace("{i8}", &(i % 8).to_string());
                    out.push(format!("{indent}{l}"));
                }
            }
            None => out.push(line.to_string()),
        }
    }
    out.join("\n")
}
