//! The test suite runs with debug assertions and overflow checks (README's test command uses
//! `--profile checked`); under a profile without them this test fails, so CI proves it.

#[test]
fn debug_assertions_and_overflow_checks_are_on() {
    let no = std::hint::black_box(false);
    let asserted = std::panic::catch_unwind(|| debug_assert!(no, "a debug assertion"));
    assert!(
        asserted.is_err(),
        "debug assertions are off: run the suite with --profile checked (see README)"
    );
    let top: u8 = std::hint::black_box(u8::MAX);
    let overflowed = std::panic::catch_unwind(|| top + 1);
    assert!(overflowed.is_err(), "u8::MAX + 1 must panic under test");
}
