fn main() {
    eprintln!("beamrad: the command line is being written");
    std::process::exit(1);
}
