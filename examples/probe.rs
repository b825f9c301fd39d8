use cntqc::material::sheet::Sheet;
use cntqc::potential::{default_rebo_path, Cutoff, Rebo};
fn main() {
    let p = default_rebo_path().unwrap();
    let rebo = Rebo::load(&p, Cutoff::MtbG2).unwrap();
    let sheet = Sheet::new(rebo).unwrap();
    println!("a0 = {:.10}", sheet.a0());
    println!("{:?}", sheet.state([0.0, 0.0, 0.0], true).unwrap());
    println!("{:?}", sheet.state([0.05, 0.0, 0.0], false).unwrap());
    println!("{:?}", sheet.state([0.05, 0.0, 0.0], true).unwrap());
    println!("{:?}", sheet.moduli(true).unwrap());
    println!("{:?}", sheet.moduli(false).unwrap());
}
