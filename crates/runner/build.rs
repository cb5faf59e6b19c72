//! Rebuild when a migration is added: `sqlx::migrate!` embeds the files at compile time, and
//! cargo does not otherwise notice new files in a directory outside the crate (STACK.md).
fn main() {
    println!("cargo:rerun-if-changed=../../migrations");
}
