//! `vln-bench obs build`: all layers of the ground-truth observation of every included
//! viewpoint (structure panoramas and features, caption words, detections), timed, cached,
//! and optionally drawn with their captions.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use r2r::categories::Categories;
use r2r::observation::annotations::Annotations;
use r2r::observation::painting::Layers;
use r2r::observation::pano::PanoSize;
use r2r::observation::store::{default_cache_dir, GroundTruth, ObsSettings, Origin};
use rayon::prelude::*;

use crate::commands::Globals;
use harness::draw::{chars_for, horizon_lines, strip_with_captions, Row};

/// Arguments of `vln-bench obs build`.
#[derive(Debug, clap::Args)]
pub struct BuildArgs {
    /// Which annotations to paint: `own`, or `far:<metres>` [default: far:4, chosen by
    /// `obs grounding --settings`]
    #[arg(long)]
    layers: Option<String>,
    /// Cache the result in DIR [default: $VLN_BENCH_CACHE; no caching when unset]
    #[arg(long, value_name = "DIR")]
    cache: Option<PathBuf>,
    /// Also draw every viewpoint's panorama into DIR/<scan>/<viewpoint>.png
    #[arg(long, value_name = "DIR")]
    render: Option<PathBuf>,
}

pub fn run(g: &Globals, args: BuildArgs) -> Result<()> {
    let layers: Layers = match &args.layers {
        Some(l) => l.parse().map_err(anyhow::Error::msg)?,
        None => ObsSettings::default().layers,
    };
    let settings = ObsSettings {
        layers,
        ..ObsSettings::default()
    };
    let data = g.data()?;
    let categories = Categories::load(&data)?;
    let cache = args.cache.clone().or_else(default_cache_dir);
    let start = Instant::now();
    let (gt, origin) = GroundTruth::load_or_build(&data, &categories, settings, cache.as_deref())?;
    let secs = start.elapsed().as_secs_f64();
    let what = match &origin {
        Origin::Built(None) => "built (not cached)".to_string(),
        Origin::Built(Some(f)) => format!("built and cached in {}", f.display()),
        Origin::Cached(f) => format!("read from the cache {}", f.display()),
    };
    println!(
        "ground truth of {} viewpoints in {} scans ({}x{} panoramas, layers {layers} and detections, their features; captions as {} words; detections): {what} in {secs:.2} s",
        gt.num_viewpoints(),
        gt.scans().count(),
        settings.size.height,
        settings.size.width,
        gt.vocab().len(),
    );
    if g.timing {
        eprintln!("timing: all layers of all viewpoints: {secs:.3} s");
    }
    if let Some(dir) = &args.render {
        render_all(g, dir, settings, &categories)?;
    }
    Ok(())
}

/// Draws every included viewpoint at 256x128.
fn render_all(
    g: &Globals,
    dir: &std::path::Path,
    settings: ObsSettings,
    categories: &Categories,
) -> Result<()> {
    let data = g.data()?;
    let annotations = Annotations::load(&data, categories)?;
    let graphs = annotations.graphs();
    let size = PanoSize {
        height: 128,
        width: 256,
    };
    let total: usize = graphs.values().map(|g| g.len()).sum();
    let bar = ProgressBar::new(total as u64).with_style(
        ProgressStyle::with_template("rendering {bar:40} {pos}/{len} viewpoints, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let start = Instant::now();
    let mut written = 0;
    for (scan, graph) in graphs {
        let out = dir.join(scan);
        std::fs::create_dir_all(&out)
            .with_context(|| format!("cannot create {}", out.display()))?;
        let panos = annotations.paint(scan, graph.ids(), ObsSettings { size, ..settings })?;
        let langnav = annotations.scan(scan)?.langnav;
        graph
            .ids()
            .par_iter()
            .zip(&panos)
            .enumerate()
            .map(|(node, (vp, pano))| -> Result<()> {
                let lines =
                    horizon_lines(|ix| langnav.caption(node as u32, ix), chars_for(size.width));
                let img = strip_with_captions(
                    &[Row {
                        caption: format!("{scan} {vp}"),
                        pano,
                    }],
                    &[lines],
                    categories,
                );
                let file = out.join(format!("{vp}.png"));
                harness::draw::save_png(&img, &file)?;
                bar.inc(1);
                Ok(())
            })
            .collect::<Result<()>>()?;
        written += panos.len();
    }
    bar.finish_and_clear();
    println!(
        "rendered {written} of {total} viewpoints into {} in {:.1} s",
        dir.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
