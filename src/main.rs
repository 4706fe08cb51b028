//! The `ridegym` command line.
fn main() {
    println!("ridegym: (being written)");
}
