//! Development aid: a PNG mosaic of object crops, one row per kind, the first crop of up to
//! `--per N` objects each, to look at what the classifier is given.
//!
//! `cargo run --release --example crop_mosaic -- --out mosaic.png [--per N] DIRS…`
use vip_review::lab::classifier_eval::CropSet;
use vip_review::track::CROP_SIZE;

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut take = |flag: &str| -> Option<String> {
        let i = args.iter().position(|a| a == flag)?;
        let v = args[i + 1].clone();
        args.drain(i..i + 2);
        Some(v)
    };
    let out = take("--out").expect("--out FILE");
    let per: usize = take("--per").map_or(12, |v| v.parse().expect("a number"));
    let dirs: Vec<std::path::PathBuf> = args.iter().map(Into::into).collect();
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
