//! The encode stage of the worker pipeline: argmax of the network's logits, the frame's
//! scores, and its output files (BEV or IPM class map, panel), written atomically.

use super::outdir::{self, OutputDir};
use super::panel::{Panel, PanelContent};
use super::records::{FrameRecord, RECORDS_DIR};
use super::scores::Scores;
use super::validate::Setup;
use super::workers::{Slot, Work};
use crate::bev::metrics::ConfusionMatrix;
use crate::Result;

/// Where the encoders write: the prepared output folder and, with panels, the panel renderer.
pub(super) struct Outputs {
    pub dir: OutputDir,
    pub panel: Option<Panel>,
    /// Write `frames/<frame>.json` after each frame's PNGs (`--shard`, `--resume`).
    pub records: bool,
}

/// Per encode worker: scores and a frame-level matrix for the panel caption.
pub(super) struct EncodeState {
    pub scores: Scores,
    /// This frame's matrices (network, IPM), added to `scores` once its files are written.
    frame_net: ConfusionMatrix,
    frame_ipm: ConfusionMatrix,
    pub written: usize,
    best: Vec<f32>,
}

impl EncodeState {
    pub(super) fn new(class_names: Vec<String>, has_net: bool) -> EncodeState {
        let n = class_names.len();
        EncodeState {
            scores: Scores::new(class_names, has_net),
            frame_net: ConfusionMatrix::new(n),
            frame_ipm: ConfusionMatrix::new(n),
            written: 0,
            best: Vec::new(),
        }
    }
}

/// Index of the largest of K planes per cell (first on ties): `logits` `[K][hw]` -> `out` `[hw]`;
/// `best` is scratch.
pub fn argmax_into(logits: &[f32], k: usize, best: &mut Vec<f32>, out: &mut Vec<u8>) {
    let hw = logits.len().checked_div(k).unwrap_or(0);
    out.clear();
    out.resize(hw, 0);
    if k == 0 {
        return;
    }
    best.clear();
    best.extend_from_slice(&logits[..hw]);
    for c in 1..k {
        let plane = &logits[c * hw..(c + 1) * hw];
        for i in 0..hw {
            if plane[i] > best[i] {
                best[i] = plane[i];
                out[i] = c as u8;
            }
        }
    }
}

/// Argmax, the frame's scores and its output files.
pub(super) fn encode_frame(work: &Work<'_>, slot: &mut Slot, st: &mut EncodeState) -> Result<()> {
    let (setup, has_net) = (work.setup, work.has_net);
    if has_net {
        argmax_into(&slot.logits, setup.out_classes, &mut st.best, &mut slot.net);
    }
    if slot.has_label {
        st.frame_ipm.counts.fill(0);
        st.frame_ipm.ignored = 0;
        st.frame_ipm.add(&slot.ipm, &slot.label)?;
        st.frame_net.counts.fill(0);
        st.frame_net.ignored = 0;
        if has_net {
            st.frame_net.add(&slot.net, &slot.label)?;
        }
    }
    write_outputs(work, slot, st)?;
    if slot.has_label {
        st.scores.frames += 1;
        st.scores.ipm.merge(&st.frame_ipm)?;
        if let Some(n) = st.scores.network.as_mut() {
            n.merge(&st.frame_net)?;
        }
    }
    if let Some(c) = &slot.seg_conf {
        st.scores
            .segmenter
            .get_or_insert_with(|| ConfusionMatrix::new(c.n))
            .merge(c)?;
    }
    Ok(())
}

/// The class map (`bev/` or `ipm/`) and, with panels, the panel of a frame.
fn write_outputs(work: &Work<'_>, slot: &mut Slot, st: &mut EncodeState) -> Result<()> {
    let (setup, has_net) = (work.setup, work.has_net);
    let (h, w) = setup.size;
    let Some(out) = work.out else {
        return Ok(());
    };
    let (sub, map) = if has_net {
        ("bev", &slot.net)
    } else {
        ("ipm", &slot.ipm)
    };
    setup.bev_palette.decode(map, &mut slot.rgb);
    let path = out.dir.path(sub).join(format!("{}.png", slot.name));
    outdir::write_png(&path, w, h, &slot.rgb, &mut slot.png)?;
    st.written += 1;
    if let Some(panel) = &out.panel {
        write_panel(setup, &out.dir, panel, has_net, slot, st)?;
    }
    if out.records {
        // An unlabelled frame records zero matrices (it adds nothing to the scores).
        let n = st.frame_ipm.n;
        let (net, ipm) = if slot.has_label {
            (st.frame_net.clone(), st.frame_ipm.clone())
        } else {
            (ConfusionMatrix::new(n), ConfusionMatrix::new(n))
        };
        let record = FrameRecord {
            frame: slot.name.clone(),
            labelled: slot.has_label,
            network: has_net.then_some(net),
            ipm,
        };
        let path = out
            .dir
            .path(RECORDS_DIR)
            .join(format!("{}.json", slot.name));
        outdir::write_atomic(&path, record.to_json().as_bytes())?;
    }
    Ok(())
}

/// `panels/<frame>.png`: cameras, IPM baseline, network and label with their frame mIoU.
fn write_panel(
    setup: &Setup,
    dir: &OutputDir,
    panel: &Panel,
    has_net: bool,
    slot: &mut Slot,
    st: &mut EncodeState,
) -> Result<()> {
    let names: Vec<&str> = setup
        .net_cameras
        .iter()
        .map(|&k| setup.rig.cameras[k].name.as_str())
        .collect();
    let cams: Vec<(&str, &[u8])> = names
        .iter()
        .zip(&slot.cams)
        .map(|(n, c)| (*n, c.as_slice()))
        .collect();
    let ipm_frame = if slot.has_label {
        format!("IPM BASELINE  MIOU {:.1}", st.frame_ipm.miou())
    } else {
        "IPM BASELINE".to_string()
    };
    let content = PanelContent {
        rgb: if setup.segmenter.is_some() {
            slot.rgb_cams.iter().map(Vec::as_slice).collect()
        } else {
            Vec::new()
        },
        cameras: cams,
        ipm: &slot.ipm,
        network: has_net.then_some(slot.net.as_slice()),
        label: slot.has_label.then_some(slot.label.as_slice()),
        network_caption: if slot.has_label && has_net {
            format!("NETWORK  MIOU {:.1}", st.frame_net.miou())
        } else {
            "NETWORK".into()
        },
        ipm_caption: ipm_frame,
    };
    panel.render(&content, &mut slot.rgb);
    let path = dir.path("panels").join(format!("{}.png", slot.name));
    outdir::write_png(
        &path,
        panel.layout.width,
        panel.layout.height,
        &slot.rgb,
        &mut slot.png,
    )?;
    st.written += 1;
    Ok(())
}
