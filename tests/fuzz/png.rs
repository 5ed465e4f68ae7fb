//! The PNG readers (`formats/src/png.rs`): bytes written to a file and read by each reader
//! (`read_size`, `read_rgb8`, `read_gray16` with and without widening, `read_raw`).
//!
//! Checked besides "no panic": a decoded image has exactly width × height pixels of its kind,
//! and what was decoded encodes (`write_rgb8`, `write_gray16`) and decodes back to itself.

use std::path::PathBuf;

use cellflow_formats::png::{read_gray16, read_raw, read_rgb8, read_size, write_gray16, write_rgb8};

use super::Target;
use super::engine::kind_of;

pub static TARGET: Target = Target {
    name: "png",
    about: "PNG files through every reader; decoded images encoded and decoded again",
    seeds,
    dictionary: &["IHDR", "IDAT", "IEND", "PLTE", "tRNS", "acTL", "fcTL", "fdAT", "\u{89}PNG\r\n\u{1a}\n"],
    run,
};

/// A file of this thread's own (tests run in parallel threads), in the temporary folder.
pub fn scratch_file(name: &str) -> PathBuf {
    let thread = format!("{:?}", std::thread::current().id()).replace(|c: char| !c.is_ascii_alphanumeric(), "");
    let dir = std::env::temp_dir().join(format!("cellflow-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a scratch folder");
    dir.join(format!("{thread}-{name}"))
}

fn run(data: &[u8]) -> String {
    let path = scratch_file("input.png");
    std::fs::write(&path, data).expect("the scratch file is writable");
    let mut outcome = String::new();
    let size = read_size(&path);
    outcome.push_str(&match &size {
        Ok(_) => "size ".to_string(),
        Err(e) => format!("size-{} ", kind_of(e)),
    });
    match read_rgb8(&path) {
        Ok(image) => {
            let (w, h) = (image.width as usize, image.height as usize);
            assert_eq!(image.pixels.len(), w * h * 3, "rgb8 pixels of a {w}x{h} image");
            assert_eq!(size.as_ref().ok(), Some(&(image.width, image.height)), "read_size agrees");
            let back = scratch_file("rgb8.png");
            write_rgb8(&back, image.width, image.height, &image.pixels).expect("a decoded image encodes");
            assert_eq!(read_rgb8(&back).expect("an encoded image decodes"), image, "rgb8 round trip");
            outcome.push_str("rgb8 ");
        }
        Err(e) => outcome.push_str(&format!("rgb8-{} ", kind_of(&e))),
    }
    for widen in [false, true] {
        match read_gray16(&path, widen) {
            Ok(image) => {
                let (w, h) = (image.width as usize, image.height as usize);
                assert_eq!(image.pixels.len(), w * h, "gray16 pixels of a {w}x{h} image");
                let back = scratch_file("gray16.png");
                write_gray16(&back, image.width, image.height, &image.pixels).expect("a decoded image encodes");
                assert_eq!(read_gray16(&back, false).expect("an encoded image decodes"), image, "gray16 round trip");
                outcome.push_str("gray16 ");
            }
            Err(e) => outcome.push_str(&format!("gray16-{} ", kind_of(&e))),
        }
    }
    match read_raw(&path) {
        Ok(raw) => {
            let bits = raw.bit_depth as usize * raw.colour_type.samples();
            let row = (raw.width as usize * bits).div_ceil(8);
            assert_eq!(raw.samples.len(), row * raw.height as usize, "raw samples of {raw:?}");
            outcome.push_str("raw");
        }
        Err(e) => outcome.push_str(&format!("raw-{}", kind_of(&e))),
    }
    outcome
}

fn encoded(width: u32, height: u32, colour: png::ColorType, depth: png::BitDepth, data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut out, width, height);
        encoder.set_color(colour);
        encoder.set_depth(depth);
        if colour == png::ColorType::Indexed {
            encoder.set_palette(vec![0, 0, 0, 255, 0, 0, 0, 255, 0]);
            encoder.set_trns(vec![0, 128]);
        }
        let mut writer = encoder.write_header().expect("header");
        writer.write_image_data(data).expect("pixels");
    }
    out
}

fn seeds() -> Vec<Vec<u8>> {
    use png::{BitDepth, ColorType};
    vec![
        encoded(3, 2, ColorType::Rgb, BitDepth::Eight, &[7; 18]),
        encoded(3, 2, ColorType::Grayscale, BitDepth::Sixteen, &[1; 12]),
        encoded(3, 2, ColorType::Grayscale, BitDepth::Eight, &[200; 6]),
        encoded(2, 2, ColorType::Rgba, BitDepth::Sixteen, &[9; 32]),
        encoded(2, 2, ColorType::GrayscaleAlpha, BitDepth::Eight, &[3; 8]),
        encoded(4, 2, ColorType::Indexed, BitDepth::Two, &[0b0001_1000, 0b1110_0100]),
        encoded(9, 1, ColorType::Grayscale, BitDepth::One, &[0b1010_1010, 0b1000_0000]),
    ]
}
