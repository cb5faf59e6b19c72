//! Prints the shipped example set `data/fabric-example.csv` on stdout:
//! `cargo run -p disco-fabric --example fabric_example > data/fabric-example.csv`.
//! The generator lives with the tests, which check the committed file equals its output.

#[path = "../tests/common/example_set.rs"]
mod example_set;

fn main() {
    print!("{}", example_set::csv_text());
}
