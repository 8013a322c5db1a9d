//! `savo-sweep`: the command line over the savo library (`savo::cli`).

// The program's allocator: mimalloc, counting each job's own heap (`savo::memory`).
#[global_allocator]
static ALLOCATOR: savo::memory::CountingAllocator = savo::memory::CountingAllocator;

fn main() -> std::process::ExitCode {
    savo::cli::main()
}
