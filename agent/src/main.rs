//! The learner. Its algorithms land in later issues; until then this binary
//! only says so, so that the workspace builds end to end.

fn main() {
    println!("agent: no algorithms yet; see the README for the env-server demo");
}
