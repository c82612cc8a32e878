//! Body geometry for the panel method (DESIGN §5.1): the structured panel [`mesh`] every body
//! uses, and the validation bodies (a sphere; the wing and the propeller follow).

pub mod mesh;
pub mod propeller;
pub mod section;
pub mod wing;
