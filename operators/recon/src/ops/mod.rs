//! The operators of the `recon` family, one file each, named after the part of `op:` after the
//! slash (`-` → `_`). Each holds the spec, the parameter reading and the message plumbing; the
//! algorithms are in the library modules.

pub mod fragments;
pub mod mesh;
pub mod objects;
pub mod obstacle_map;
pub mod odometry;
pub mod tsdf;

#[cfg(test)]
mod tests {
    use cellflow_api::Registry;

    #[test]
    fn every_operator_is_declared_in_its_own_file() {
        let mut registry = Registry::new();
        crate::register(&mut registry);
        let mut count = 0;
        for entry in registry.iter() {
            let name = entry.spec.name.strip_prefix("recon/").expect("a recon operator");
            let expected = format!("operators/recon/src/ops/{}.rs", name.replace('-', "_"));
            assert!(entry.spec.source.ends_with(&expected), "{}: declared in {}", entry.spec.name, entry.spec.source);
            count += 1;
        }
        assert_eq!(count, 6);
    }
}
