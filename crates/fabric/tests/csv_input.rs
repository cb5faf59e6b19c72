//! The CSV format of `disco fabric`: accepted variants and rejected files, with line numbers.

use disco_fabric::{ContactVector, CsvError, read_contacts, write_contacts};

fn read(text: &str) -> Result<Vec<ContactVector>, CsvError> {
    read_contacts(text.as_bytes())
}

#[test]
fn reads_columns_in_any_order_with_extras_and_spaces() {
    let v = read("ft, l ,id,nx,ny,fn\n2.5,1.0,x,0.6,0.8,10\n-1,0.5,y,0,-1,3\n").unwrap();
    assert_eq!(v.len(), 2);
    assert_eq!(v[0], ContactVector::new(0.6, 0.8, 10.0, 2.5, 1.0));
    assert_eq!((v[1].ny, v[1].f_t, v[1].l), (-1.0, -1.0, 0.5));
}

#[test]
fn normal_within_tolerance_is_normalised() {
    let v = read("nx,ny,fn,ft,l\n0.70711,0.70711,1,0,1\n").unwrap();
    let len = v[0].nx.hypot(v[0].ny);
    assert!((len - 1.0).abs() < 1e-15);
}

#[test]
fn optional_nz_and_ids_are_read_and_round_trip() {
    let v = read("nx,ny,nz,fn,ft,l,disc,other\n0,0.6,0.8,5,0,1,3,4\n1,0,0,2,1,2,4,3\n").unwrap();
    assert_eq!(v[0].nz, Some(0.8));
    assert_eq!((v[0].disc, v[0].other), (Some(3), Some(4)));
    assert_eq!(read(&write_contacts(&v)).unwrap(), v);
    let flat = vec![
        ContactVector::at_angle(0.3, 1.5, -0.25, 0.9),
        ContactVector::at_angle(3.0, 2.0, 0.1, 1.1),
    ];
    let back = read(&write_contacts(&flat)).unwrap();
    for (a, b) in flat.iter().zip(&back) {
        assert!((a.nx - b.nx).abs() < 1e-15 && (a.ny - b.ny).abs() < 1e-15);
        assert_eq!((a.f_n, a.f_t, a.l, b.nz), (b.f_n, b.f_t, b.l, None));
    }
}

#[test]
fn missing_column_is_reported_on_the_header_line() {
    let e = read("nx,ny,fn,l\n1,0,1,1\n").unwrap_err();
    assert_eq!(
        e,
        CsvError::MissingColumn {
            line: 1,
            column: "ft"
        }
    );
    assert!(
        e.to_string().starts_with("line 1: missing column `ft`"),
        "{e}"
    );
    assert_eq!(
        read("nx,ny,fn,ft,l,fn\n").unwrap_err(),
        CsvError::DuplicateColumn {
            line: 1,
            column: "fn".into()
        }
    );
}

#[test]
fn non_numeric_value_is_reported_with_its_line() {
    let e = read("nx,ny,fn,ft,l\n1,0,1,0,1\n0,1,abc,0,1\n").unwrap_err();
    assert_eq!(
        e,
        CsvError::NotNumeric {
            line: 3,
            column: "fn",
            value: "abc".into()
        }
    );
    assert!(e.to_string().starts_with("line 3:"), "{e}");
    assert_eq!(e.line(), 3);
    // An empty field is not a number either, and NaN/inf are refused.
    assert!(matches!(
        read("nx,ny,fn,ft,l\n1,0,,0,1\n"),
        Err(CsvError::NotNumeric { line: 2, .. })
    ));
    assert!(matches!(
        read("nx,ny,fn,ft,l\n1,0,NaN,0,1\n"),
        Err(CsvError::NotFinite { line: 2, .. })
    ));
}

#[test]
fn zero_length_and_non_unit_normals_are_rejected() {
    let e = read("nx,ny,fn,ft,l\n1,0,1,0,1\n0,1,1,0,1\n0,0,1,0,1\n").unwrap_err();
    assert_eq!(e, CsvError::ZeroNormal { line: 4 });
    assert_eq!(e.to_string(), "line 4: zero-length normal");
    assert!(matches!(
        read("nx,ny,fn,ft,l\n0.5,0.5,1,0,1\n"),
        Err(CsvError::NotUnitNormal { line: 2, .. })
    ));
    // With nz the length is 3D: (0.6, 0, 0.8) is a unit normal, (0.6, 0.8, 0.8) is not.
    assert!(read("nx,ny,nz,fn,ft,l\n0.6,0,0.8,1,0,1\n").is_ok());
    assert!(matches!(
        read("nx,ny,nz,fn,ft,l\n0.6,0.8,0.8,1,0,1\n"),
        Err(CsvError::NotUnitNormal { line: 2, .. })
    ));
}

#[test]
fn other_malformed_rows_are_rejected() {
    assert_eq!(read("").unwrap_err(), CsvError::Empty);
    assert_eq!(
        read("nx,ny,fn,ft,l\n1,0,1,0\n").unwrap_err(),
        CsvError::FieldCount {
            line: 2,
            expected: 5,
            found: 4
        }
    );
    assert!(matches!(
        read("nx,ny,fn,ft,l\n1,0,1,0,0\n"),
        Err(CsvError::BadLength { line: 2, .. })
    ));
    assert!(matches!(
        read("nx,ny,fn,ft,l,disc\n1,0,1,0,1,-3\n"),
        Err(CsvError::BadId { line: 2, .. })
    ));
    // A header with no rows is a valid, empty set (the analysis then says there is nothing).
    assert_eq!(read("nx,ny,fn,ft,l\n").unwrap(), vec![]);
}
