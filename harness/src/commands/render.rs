//! `vln-bench render`: a picture of the ground-truth semantic panorama of a viewpoint (the
//! annotations and the placed detections) with each horizon view's caption under its
//! heading, or a strip of them along a path.

use std::path::PathBuf;

use anyhow::{bail, Result};
use r2r::categories::Categories;
use r2r::observation::annotations::Annotations;
use r2r::observation::painting::Layers;
use r2r::observation::pano::PanoSize;
use r2r::observation::store::ObsSettings;

use super::Globals;
use harness::draw::{chars_for, check_png_name, horizon_lines, save_png, strip_with_captions, Row};

/// The most viewpoints `--path` draws (an R2R path has at most 7, an R4R path two joined).
const MAX_PATH: usize = 32;

/// Arguments of `vln-bench render`.
#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    /// The building
    #[arg(long)]
    scan: String,
    /// One viewpoint
    #[arg(long, conflicts_with = "path", required_unless_present = "path")]
    viewpoint: Option<String>,
    /// A path: viewpoints separated by commas, drawn one under another (at most 32)
    #[arg(long, value_delimiter = ',')]
    path: Vec<String>,
    /// The PNG to write
    #[arg(long)]
    out: PathBuf,
    /// Width of each panorama in pixels (its height is half)
    #[arg(long, default_value_t = 512)]
    width: usize,
    /// Which annotations to draw: `own`, or `far:<metres>` to add objects seen from visible
    /// viewpoints within that distance [default: far:4, chosen by `obs grounding
    /// --settings`]; the placed detections are drawn too
    #[arg(long)]
    layers: Option<String>,
}

pub fn run(g: &Globals, args: RenderArgs) -> Result<()> {
    if !(16..=4096).contains(&args.width) || !args.width.is_multiple_of(2) {
        bail!(
            "--width {} must be an even number of pixels in 16..=4096",
            args.width
        );
    }
    check_png_name(&args.out)?;
    let layers: Layers = match &args.layers {
        Some(l) => l.parse().map_err(anyhow::Error::msg)?,
        None => ObsSettings::default().layers,
    };
    let viewpoints: Vec<String> = match &args.viewpoint {
        Some(v) => vec![v.clone()],
        None => args.path.clone(),
    };
    if viewpoints.is_empty() {
        bail!("--path names no viewpoints");
    }
    if viewpoints.len() > MAX_PATH {
        bail!(
            "--path names {} viewpoints, more than the cap of {MAX_PATH} (the picture grows by a panorama each); draw a long path in parts",
            viewpoints.len()
        );
    }
    let data = g.data()?;
    let categories = Categories::load(&data)?;
    let settings = ObsSettings {
        size: PanoSize {
            height: args.width / 2,
            width: args.width,
        },
        layers,
        ..ObsSettings::default()
    };
    let annotations = Annotations::load(&data, &categories)?;
    let panos = annotations.paint(&args.scan, &viewpoints, settings)?;
    let scan = annotations.scan(&args.scan)?;
    let captions: Vec<Vec<String>> = viewpoints
        .iter()
        .map(|v| {
            let node = scan.graph.node(v).unwrap_or(u32::MAX);
            horizon_lines(|ix| scan.langnav.caption(node, ix), chars_for(args.width))
        })
        .collect();
    let rows: Vec<Row<'_>> = viewpoints
        .iter()
        .zip(&panos)
        .enumerate()
        .map(|(i, (v, p))| Row {
            caption: if viewpoints.len() > 1 {
                format!("{} step {i}: {v}", args.scan)
            } else {
                format!("{} {v}  (layers: {layers}, detections)", args.scan)
            },
            pano: p,
        })
        .collect();
    let img = strip_with_captions(&rows, &captions, &categories);
    save_png(&img, &args.out)?;
    println!(
        "wrote {} ({}x{}, {} panorama{})",
        args.out.display(),
        img.width(),
        img.height(),
        rows.len(),
        if rows.len() == 1 { "" } else { "s" }
    );
    Ok(())
}
