//! OBJ and PLY triangle meshes.
