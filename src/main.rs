fn main() {
    println!("cntqc");
}
