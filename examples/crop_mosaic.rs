//! Development aid: a PNG mosaic of object crops, one row per kind, the first crop of up to
//! `--per N` objects each, to look at what the classifier is given.
//!
//! `cargo run --release --example crop_mosaic -- --out mosaic.png [--per N] DIRS…`
use vip_review::lab::classifier_eval::CropSet;
use vip_review::track::CROP_SIZE;

/// A PNG mosaic of object crops, one row per kind.
#[derive(clap::Parser)]
struct Args {
    /// The PNG to write.
    #[arg(long)]
    out: std::path::PathBuf,
    /// Objects a kind.
    #[arg(long, default_value_t = 12)]
    per: usize,
    /// Synth folders.
    #[arg(required = true)]
    dirs: Vec<std::path::PathBuf>,
}

fn main() {
    let Args { out, per, dirs } = <Args as clap::Parser>::parse();
    let set = CropSet::collect(&dirs, 5.0, 20).expect("crops");
    let n = CROP_SIZE as u32;
    let mut img = image::RgbImage::new(n * per as u32, n * set.classes.len() as u32);
    for (k, name) in set.classes.iter().enumerate() {
        println!("row {k}: {name}");
        for (j, o) in set.objects.iter().filter(|o| o.class == k && !o.crops.is_empty()).take(per).enumerate() {
            let c = &o.crops[o.crops.len() / 2];
            for y in 0..n {
                for x in 0..n {
                    let i = ((y * n + x) * 3) as usize;
                    img.put_pixel(j as u32 * n + x, k as u32 * n + y, image::Rgb([c[i], c[i + 1], c[i + 2]]));
                }
            }
        }
    }
    img.save(&out).expect("write the mosaic");
}
