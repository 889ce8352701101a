use controllers::dc_motor::Case;

#[test]
fn print_all() {
    for c in Case::ALL {
        let m = c.setup().metrics(6.0, 0.5);
        println!("{} {}", c.name(), serde_json::to_string(&m).unwrap());
    }
}
