//! ROS map_server files of a `cellflow/OccupancyGrid` structured message: `NAME.pgm` (binary
//! P5, first row = top of the map) and `NAME.yaml` (image, resolution, origin, negate,
//! occupied_thresh, free_thresh), the pair `map_server` and `nav2_map_server` load.
//!
//! The payload is [`OccupancyGridMsg`] (schemas), as `recon/obstacle-map` emits it.

use cellflow_schemas::OccupancyGridMsg;

/// The binary PGM (P5) bytes.
pub fn pgm(grid: &OccupancyGridMsg) -> Vec<u8> {
    let mut bytes = format!("P5\n# cellflow recon/obstacle-map\n{} {}\n255\n", grid.width, grid.height).into_bytes();
    bytes.extend_from_slice(&grid.pixels);
    bytes
}

/// The map_server YAML naming `image` (the PGM's file name, relative to the YAML).
pub fn yaml(grid: &OccupancyGridMsg, image: &str) -> String {
    let [x, y, yaw] = grid.origin;
    format!(
        "image: {image}\nmode: trinary\nresolution: {}\norigin: [{x}, {y}, {yaw}]\nnegate: {}\n\
         occupied_thresh: {}\nfree_thresh: {}\n",
        grid.resolution, grid.negate, grid.occupied_thresh, grid.free_thresh
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pgm_and_yaml() {
        let grid = OccupancyGridMsg {
            width: 2,
            height: 1,
            resolution: 0.05,
            origin: [-1.0, 2.5, 0.0],
            negate: 0,
            occupied_thresh: 0.65,
            free_thresh: 0.196,
            floor_height: 0.0,
            robot_diameter: 0.6,
            pixels: vec![0, 254],
        };
        grid.validate().unwrap();
        assert_eq!(pgm(&grid), b"P5\n# cellflow recon/obstacle-map\n2 1\n255\n\x00\xfe");
        let yaml = yaml(&grid, "map.pgm");
        assert!(yaml.contains("image: map.pgm\n") && yaml.contains("origin: [-1, 2.5, 0]\n"), "{yaml}");
        assert!(OccupancyGridMsg { pixels: vec![0], ..grid }.validate().is_err());
    }
}
